"""SIGKILL at random moments of the checkpoint paths (issue 28): a single model, a team, best/, the seeds driver;
and of `deploy --sim` (issue 40).

Each round: a real `sb3-aen train` subprocess is stopped by SIGTERM (a resumable checkpoint A), resumed, and the
resume is sent SIGTERM and then SIGKILL a random few milliseconds later (so the kill lands inside the save of
checkpoint B, of best/ or of the logs), or SIGKILL alone at a random moment of training. Whatever the kill hit,
the folder must hold a whole checkpoint (A or B: never none), whose replay buffer has every transition the
checkpoint counts; a resume must repair whatever the kill left (no leftover) and complete the run; and
``seeds --resume`` must count it interrupted, never broken (a broken seed is deleted and retrained).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sb3_aen.workflows.runs import read_run

pytestmark = pytest.mark.slow

TINY = ["--set", "learning_starts=30", "batch_size=16", "buffer_size=100000", "policy_kwargs=dict(net_arch=[16])"]
ROOT = Path(__file__).resolve().parents[1]
LEFTOVERS = (".*.tmp*", ".team.*", ".best.*", ".checkpoint.pending.json", "snapshots/.*", "best/.*")


def _cli() -> list[str]:
    script = Path(sys.executable).with_name("sb3-aen")
    return [str(script)] if script.exists() else [sys.executable, "-m", "sb3_aen.cli"]


def _wait(predicate, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _rows(path: Path) -> int:
    try:
        return max(0, len(path.read_text().splitlines()) - 1)
    except OSError:
        return 0


def _status(run: Path) -> str | None:
    try:
        return json.loads((run / "run.json").read_text()).get("status")
    except (OSError, ValueError):
        return None


def _stop(proc: subprocess.Popen, run: Path, rng: np.random.Generator, mode: str) -> None:
    """Once ``proc`` has trained a little: SIGTERM (then SIGKILL ``kill_ms`` later), or SIGKILL alone."""
    start = _rows(run / "episodes.csv")
    _wait(lambda: _rows(run / "episodes.csv") >= start + 3 or proc.poll() is not None, 180, "a few episodes")
    time.sleep(float(rng.uniform(0.0, 0.5)))
    if mode == "kill":
        proc.kill()
    else:
        proc.send_signal(signal.SIGTERM)
        if mode == "term+kill":
            time.sleep(float(rng.uniform(0.0, 0.4)))  # lands inside the checkpoint save, or just after it
            proc.kill()
    proc.wait(timeout=180)


def _check_checkpoint(run: Path, kind: str) -> int:
    """The checkpoint on disk is whole and holds every transition it counts; returns its step count."""
    import torch as th

    th.set_num_threads(1)
    from sb3_aen.td3 import TD3
    from sb3_aen.workflows.run_checkpoints import checkpoint_steps

    steps = checkpoint_steps(run, kind)
    assert steps is not None and steps > 0, f"{run}: no checkpoint left"
    if kind == "single":
        model = TD3.load(run / "model.zip", device="cpu")
        model.load_replay_buffer(run / "replay_buffer.pkl")
        assert model.num_timesteps == steps and model.replay_buffer.size() == steps, (model.num_timesteps, steps)
    else:
        from sb3_aen.multiagent import team_checkpoint as team_ckpt

        manifest, _env, models = team_ckpt.load_team(run / "team", load_replay_buffers=True)
        assert manifest["num_timesteps"] == steps
        for agent, model in models.items():
            assert model.replay_buffer.size() == steps, (agent, model.replay_buffer.size(), steps)
    best = run / "best"
    if best.exists():  # best/ is whole: its manifest and its model say the same step count
        info = read_run(best)
        assert info.status == "complete" and info.num_timesteps > 0
    return steps


def _leftovers(run: Path) -> list[str]:
    return sorted(str(p.relative_to(run)) for pattern in LEFTOVERS for p in run.glob(pattern))


@pytest.mark.parametrize("algo, kind", [("td3", "single"), ("aen_td3", "team")])
def test_sigkill_anywhere_in_the_checkpoint_paths_loses_nothing(tmp_path, algo, kind):
    from sb3_aen.workflows.seeds import _run_state
    from sb3_aen.workflows.training import resume_run

    rng = np.random.default_rng(28 if kind == "single" else 29)
    for round_ in range(3):
        run = tmp_path / f"{algo}_seed{round_}"
        first = subprocess.Popen([*_cli(), "train", "--algo", algo, "--env", "cooperative", "--timesteps", "100000",
                                  "--out", str(run), "--eval-freq", "100", "--no-progress-bar", *TINY],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        _stop(first, run, rng, "term")
        assert _status(run) == "interrupted", first.stderr.read()
        a = _check_checkpoint(run, kind)
        for mode in ("term+kill", "kill"):
            resumed = subprocess.Popen([*_cli(), "train", "--resume", str(run), "--no-progress-bar"],
                                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            _stop(resumed, run, rng, mode)
            assert _run_state(run, repair=True) == "interrupted", (mode, resumed.stderr.read())
            assert not _leftovers(run), (mode, _leftovers(run))
            b = _check_checkpoint(run, kind)
            assert b >= a, (mode, a, b)  # checkpoint A, or the newer B: never an older one, never none
            a = b
        manifest = json.loads((run / "run.json").read_text())
        manifest["timesteps"] = a + 40  # finish quickly
        (run / "run.json").write_text(json.dumps(manifest))
        resume_run(run)
        info = read_run(run)
        assert info.status == "complete" and info.num_timesteps == a + 40
        assert not _leftovers(run) and not (run / "replay_buffer.pkl").exists()


def test_sigkill_of_the_seeds_driver_at_random_moments_keeps_every_seed(tmp_path):
    """The driver killed at random moments, then `seeds --resume`: every seed ends complete, none retrained."""
    rng = np.random.default_rng(30)
    out = tmp_path / "study"
    argv = [*_cli(), "seeds", "--algo", "td3", "--seeds", "0-1", "--jobs", "2", "--out", str(out), "--env",
            "cooperative", "--timesteps", "3000", "--eval-freq", "500", *TINY[:1], *TINY[1:]]
    resumed_from: dict[int, list[int]] = {0: [], 1: []}
    for _ in range(2):
        driver = subprocess.Popen([*argv, "--resume"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                  start_new_session=True)
        _wait(lambda d=driver: all(_rows(out / f"td3_seed{s}" / "episodes.csv") > 3 for s in (0, 1)) or d.poll() is not None,
              180, "both seeds training")
        time.sleep(float(rng.uniform(0.5, 3.0)))
        driver.kill()
        driver.wait()
        for s in (0, 1):  # the workers saw their driver go and stopped with a checkpoint
            _wait(lambda s=s: _status(out / f"td3_seed{s}") in ("interrupted", "complete"), 120, f"seed {s} to stop")
            manifest = json.loads((out / f"td3_seed{s}" / "run.json").read_text())
            resumed_from[s].append(manifest["num_timesteps"])
    final = subprocess.run([*argv, "--resume"], capture_output=True, text=True, timeout=900)
    assert final.returncode == 0, final.stderr
    for s in (0, 1):
        info = read_run(out / f"td3_seed{s}")
        assert info.status == "complete" and info.num_timesteps == 3000
        if "resumed_from" in info.manifest:  # continued from its last checkpoint, not retrained from zero
            assert info.manifest["resumed_from"] == resumed_from[s][-1]
        assert not _leftovers(out / f"td3_seed{s}")
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]


def _dot_entries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_sigkill_of_deploy_sim_at_random_moments_leaves_nothing_the_next_deploy_keeps(tmp_path):
    """Issue 40 item 3: `deploy EXPORT --sim` SIGKILLed at random moments (before, while and after it writes its
    logs). Whatever the kill hit, `EXPORT/deploy_runs` is an earlier deploy's whole output or the new one's, and the
    next deploy works and leaves no `.deploy_runs.tmp-*` / `.old-*` behind; nor does `export --overwrite`."""
    from sb3_aen.cli import main
    from sb3_aen.deploy.outputs import MARKER

    rng = np.random.default_rng(40)
    run = ROOT / "checkpoints" / "aen_td3"
    export = tmp_path / "exported"
    assert main(["export", str(run), "--out", str(export), "--parity-samples", "0"]) == 0
    deploy = [*_cli(), "deploy", str(export), "--sim", "--policy-steps", "8"]
    t0 = time.monotonic()
    first = subprocess.run(deploy, capture_output=True, text=True, timeout=300)
    whole = time.monotonic() - t0
    assert first.returncode in (0, 1), first.stderr  # 8 policy steps lift nothing; the logs are written either way
    killed_inside = 0
    for round_ in range(6):
        proc = subprocess.Popen(deploy, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if round_ % 2:  # a random moment once the logs are being written (the temporary folder exists)
            _wait(lambda p=proc: list(export.glob(".deploy_runs.tmp-*")) or p.poll() is not None, 300, "the deploy's logs")
            time.sleep(float(rng.uniform(0.0, 1.0)))
        else:  # a random moment of the whole command, start-up included
            time.sleep(float(rng.uniform(0.0, whole)))
        killed_inside += bool(_dot_entries(export))
        proc.kill()
        proc.wait(timeout=60)
        logs = export / "deploy_runs"
        assert not logs.exists() or ((logs / MARKER).is_file() and (logs / "summary.json").is_file()), round_
        assert main(["deploy", str(export), "--sim", "--policy-steps", "2"]) in (0, 1)
        assert (logs / "summary.json").is_file() and _dot_entries(export) == [], (round_, _dot_entries(export))
    assert killed_inside >= 3  # most kills landed while the deploy had its temporary folder
    proc = subprocess.Popen(deploy, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait(lambda: list(export.glob(".deploy_runs.tmp-*")) or proc.poll() is not None, 300, "the deploy's logs")
    proc.kill()
    proc.wait(timeout=60)
    assert main(["export", str(run), "--out", str(export), "--parity-samples", "0", "--overwrite"]) == 0
    assert _dot_entries(export) == [] and (export / "deploy_runs" / "summary.json").is_file()
    assert _dot_entries(tmp_path) == []


def test_the_fuzz_helpers_see_a_leftover(tmp_path):
    (tmp_path / ".model.zip.tmp-1.zip").write_bytes(b"x")
    (tmp_path / "best").mkdir()
    (tmp_path / "best" / ".model.zip.tmp-2.zip").write_bytes(b"x")
    assert _leftovers(tmp_path) == [".model.zip.tmp-1.zip", "best/.model.zip.tmp-2.zip"]
    assert os.path.isdir(tmp_path / "best")
