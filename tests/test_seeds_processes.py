"""One process per run, workers that die with their driver, a stop that stops the queue (issue 28, items 3 and 10).

Real processes and real signals: a driver is a ``sb3-aen seeds`` subprocess on the cooperative env, killed or
interrupted while its workers train.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sb3_aen.workflows.locks import RunBusy, holder, run_lock
from sb3_aen.workflows.seeds import run_seeds

COOP = dict(env="cooperative", model_kwargs={"learning_starts": 50, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}})
SEEDS_ARGS = ["--env", "cooperative", "--set", "learning_starts=50", "batch_size=16", "policy_kwargs=dict(net_arch=[16])",
              "--eval-freq", "0"]


def _hold_lock(path: Path) -> subprocess.Popen:
    """A separate process holding ``path``'s run lock until killed."""
    code = ("import sys, time; from sb3_aen.workflows.locks import run_lock\n"
            f"with run_lock({str(path)!r}):\n    print('held', flush=True); time.sleep(600)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_run_lock_is_exclusive_and_dies_with_its_process(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    assert holder(run) is None
    proc = _hold_lock(run)
    try:
        assert holder(run) == f"pid {proc.pid} on {os.uname().nodename}"
        with pytest.raises(RunBusy, match=rf"is being trained by pid {proc.pid} on "), run_lock(run):
            pass
    finally:
        proc.kill()  # SIGKILL: no cleanup runs, the kernel drops the lock
        proc.wait()
    assert holder(run) is None
    with run_lock(run), run_lock(run):  # re-entrant within a process
        assert holder(run) is None  # this process's own lock is not "another process"


def test_seeds_resume_leaves_a_seed_another_process_trains_alone(tmp_path, capsys):
    run_seeds("td3", "0-1", tmp_path, jobs=1, timesteps=60, eval_freq=0, verbose=0, **COOP)
    busy = tmp_path / "td3_seed1"
    manifest = json.loads((busy / "run.json").read_text())
    manifest["status"] = "running"
    (busy / "run.json").write_text(json.dumps(manifest))
    before = sorted((p.name, p.stat().st_mtime_ns) for p in busy.rglob("*") if p.name != ".lock")
    proc = _hold_lock(busy)
    try:
        summary = run_seeds("td3", "0-1", tmp_path, jobs=1, timesteps=60, resume=True, eval_freq=0, verbose=1, **COOP)
    finally:
        proc.kill()
        proc.wait()
    row = next(r for r in summary["runs"] if r["seed"] == 1)
    assert "is being trained by pid" in row["error"] and "not run here" in row["error"]
    assert sorted((p.name, p.stat().st_mtime_ns) for p in busy.rglob("*") if p.name != ".lock") == before
    assert "seed 1: " in capsys.readouterr().err


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _start_driver(out: Path, seeds: str, jobs: int, timesteps: int) -> subprocess.Popen:
    argv = [sys.executable, "-m", "sb3_aen.cli", "seeds", "--algo", "td3", "--seeds", seeds, "--out", str(out),
            "--jobs", str(jobs), "--timesteps", str(timesteps), *SEEDS_ARGS]
    return subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _wait_for(predicate, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def _training(run: Path) -> bool:
    return any(run.parent.glob(f".{run.name}.partial-*/episodes.csv")) or (run / "episodes.csv").is_file()


@pytest.mark.slow
def test_workers_stop_with_a_killed_driver_and_leave_resumable_checkpoints(tmp_path):
    out = tmp_path / "study"
    driver = _start_driver(out, "0-1", jobs=2, timesteps=50_000)
    try:
        _wait_for(lambda: all(_training(out / f"td3_seed{s}") for s in (0, 1)), 180, "both seeds to train")
        workers = [p for p in _children(driver.pid) if _alive(p)]
        assert len(workers) >= 2
        driver.kill()  # SIGKILL: the driver runs no cleanup
        driver.wait()
        _wait_for(lambda: not any(_alive(p) for p in workers), 120, "the workers to exit")
    finally:
        if driver.poll() is None:
            driver.kill()
    # each worker took the SIGTERM path: a resumable checkpoint (status interrupted), which --resume continues
    for s in (0, 1):
        manifest = json.loads((out / f"td3_seed{s}" / "run.json").read_text())
        assert manifest["status"] == "interrupted" and 0 < manifest["num_timesteps"] < 50_000


@pytest.mark.slow
def test_ctrl_c_checkpoints_the_running_seed_and_starts_no_other(tmp_path):
    out = tmp_path / "study"
    driver = _start_driver(out, "0-2", jobs=1, timesteps=50_000)
    try:
        _wait_for(lambda: _training(out / "td3_seed0"), 180, "seed 0 to train")
        os.killpg(driver.pid, signal.SIGINT)  # Ctrl-C in a terminal reaches the whole process group
        rc = driver.wait(timeout=180)
    finally:
        if driver.poll() is None:
            driver.kill()
    assert rc != 0
    assert not list(out.glob(".td3_seed1*")) and not (out / "td3_seed1").exists()  # the queue stopped
    assert not list(out.glob(".td3_seed2*")) and not (out / "td3_seed2").exists()
    assert json.loads((out / "td3_seed0" / "run.json").read_text())["status"] == "interrupted"
