"""A table of every writing command x every kind of destination, with and without --overwrite: whatever the
command answers, no file outside its destination changes, and a refused command changes nothing at all."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from sb3_aen.cli import main
from tests.run_folders import copy_as_trained_run

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--set", "learning_starts=20", "batch_size=16", "buffer_size=1000", "policy_kwargs=dict(net_arch=[16])"]


def tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (hidden ones too) with its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Path:
    """A workspace: two runs (single, team), an export, a share copy, a deploy output, a foreign folder, a file."""
    ws = tmp_path_factory.mktemp("template")
    copy_as_trained_run(ROOT / "checkpoints" / "td3", ws / "runs" / "td3")
    copy_as_trained_run(ROOT / "checkpoints" / "aen_td3", ws / "runs" / "aen")
    assert main(["export", str(ws / "runs" / "td3"), "--out", str(ws / "exported")]) == 0
    assert main(["share", str(ws / "runs" / "td3"), "--out", str(ws / "shared")]) == 0
    assert main(["deploy", "--sim", "--scripted", "--policy-steps", "1", "--out", str(ws / "deployed")]) in (0, 1)
    (ws / "notes").mkdir()
    (ws / "notes" / "todo.txt").write_text("keep me")
    (ws / "eval.json").write_text('{"mine": 1}')
    return ws


# destination name -> what lives there in the template ("" = the workspace itself)
TARGETS = ["", "runs", "runs/td3", "runs/aen/team", "exported", "shared", "deployed", "notes", "eval.json", "new"]
COMMANDS = {
    "train": lambda ws, out: ["train", "--algo", "td3", "--env", "cooperative", "--timesteps", "30", "--eval-freq", "0",
                              "--no-progress-bar", "--out", out, *TINY],
    "share": lambda ws, out: ["share", str(ws / "runs" / "td3"), "--out", out],
    "export": lambda ws, out: ["export", str(ws / "runs" / "aen"), "--out", out, "--parity-samples", "0"],
    "evaluate": lambda ws, out: ["evaluate", str(ws / "runs" / "td3"), "--set", "horizon=1", "--json", out],
    "deploy": lambda ws, out: ["deploy", "--sim", "--scripted", "--policy-steps", "1", "--out", out],
}
# what each command may replace (with --overwrite), and create when it does not exist
MAY_REPLACE = {"train": {"runs/td3"}, "share": {"shared"}, "export": {"exported"},
               "evaluate": set(), "deploy": {"deployed"}}


@pytest.mark.parametrize("overwrite", [False, True], ids=["plain", "overwrite"])
@pytest.mark.parametrize("target", TARGETS)
@pytest.mark.parametrize("command", list(COMMANDS))
def test_no_file_outside_the_destination_changes(template, tmp_path, command, target, overwrite, capsys):
    ws = tmp_path / "ws"
    shutil.copytree(template, ws)
    if command == "evaluate" and target not in ("eval.json", "new"):
        target_path = ws / target / "result.json" if target else ws / "result.json"  # --json takes a file
    else:
        target_path = ws / target if target else ws
    if command == "evaluate" and target == "new":
        target_path = ws / "new.json"
    before = tree(ws)
    argv = COMMANDS[command](ws, str(target_path)) + (["--overwrite"] if overwrite else [])
    rc = main(argv)
    capsys.readouterr()
    after = tree(ws)
    rel = str(target_path.relative_to(ws)) if target_path != ws else ""
    outside = {k: v for k, v in before.items() if not (rel == "" or k == rel or k.startswith(rel + "/"))}
    changed_outside = sorted(k for k in outside if after.get(k) != outside[k])
    assert not changed_outside, (command, target, overwrite, rc, changed_outside)
    if rc == 2:
        assert after == before, (command, target, overwrite, "refused, yet changed")
    exists_before = rel == "" or any(k == rel or k.startswith(rel + "/") for k in before)
    if exists_before and rel and rc in (0, 1):  # replaced something that existed: only its own kind, with --overwrite
        assert overwrite and target in MAY_REPLACE[command], (command, target, overwrite, rc)
    if rel == "":
        assert rc == 2  # the whole workspace is never a destination
    if target == "new" or (overwrite and target in MAY_REPLACE[command]):
        assert rc in (0, 1) and target_path.exists(), (command, target, overwrite, rc)  # the table really writes
    left = [p.name for p in ws.iterdir() if p.name.startswith(".") and ("tmp" in p.name or "old" in p.name
                                                                        or "partial" in p.name)]
    assert not left, left


def test_overwrite_of_a_live_run_is_refused_and_the_live_run_goes_on_intact(tmp_path, capsys):
    """Issue 40 item 2: while `train` trained R, `train --out R --overwrite` returned 0 and R ended up mixing two
    runs; `finetune PARENT --out R --overwrite` deleted the trainer's checkpoint under it."""
    import json
    import signal
    import subprocess
    import sys
    import time

    from sb3_aen.workflows.runs import read_run
    from sb3_aen.workflows.training import resume_run

    script = Path(sys.executable).with_name("sb3-aen")
    cli = [str(script)] if script.exists() else [sys.executable, "-m", "sb3_aen.cli"]
    live = tmp_path / "R"
    parent = tmp_path / "aen"
    shutil.copytree(ROOT / "checkpoints" / "aen_td3", parent)
    proc = subprocess.Popen([*cli, "train", "--algo", "td3", "--env", "cooperative", "--timesteps", "100000", "--out",
                             str(live), "--eval-freq", "0", "--no-progress-bar", "--seed", "3", *TINY],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and proc.poll() is None and len(
                (live / "episodes.csv").read_text().splitlines() if (live / "episodes.csv").is_file() else []) < 3:
            time.sleep(0.2)
        assert proc.poll() is None, proc.stderr.read()
        attempts = (
            ["train", "--algo", "td3", "--env", "cooperative", "--timesteps", "30", "--seed", "9", "--eval-freq", "0",
             "--no-progress-bar", "--out", str(live), "--overwrite", *TINY],
            ["finetune", str(parent), "--delta", "0.015", "--timesteps", "5", "--out", str(live), "--overwrite"],
        )
        for argv in attempts:
            assert main(argv) == 2, argv[0]
            err = capsys.readouterr().err.strip()
            assert len(err.splitlines()) == 1 and f"{live} is being trained by pid {proc.pid}" in err, err
            assert "--overwrite" in err, err
        assert proc.poll() is None  # the live run was not disturbed
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["R", "aen"]  # no partial of a second run beside it
    run = read_run(live)
    assert run.status == "interrupted" and run.seed == 3 and run.config["seed"] == 3
    manifest = json.loads((live / "run.json").read_text())
    manifest["timesteps"] = manifest["num_timesteps"] + 10  # finish quickly
    (live / "run.json").write_text(json.dumps(manifest))
    resume_run(live, eval_freq=0)
    run = read_run(live)
    assert run.status == "complete" and run.seed == 3 and run.num_timesteps == manifest["timesteps"]
