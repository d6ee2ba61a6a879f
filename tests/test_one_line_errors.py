"""Damaged run folders, unwritable destinations and a bare Ctrl-C: one line naming the file and the fix, never a
traceback (issue 28, "unclear errors")."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest

from sb3_aen.cli import main

ROOT = Path(__file__).resolve().parents[1]


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sb3-aen: error: "), err
    return err[0]


def _edit(path: Path, edit) -> None:
    data = json.loads(path.read_text())
    path.write_text(json.dumps(edit(data)))


@pytest.mark.parametrize("damage, message", [
    (lambda r: (r / "config.json").write_text("[]"), "config.json: expected a JSON object"),
    (lambda r: _edit(r / "config.json", lambda c: {**c, "env_kwargs": [1, 2]}), "'env_kwargs' must be an object"),
    (lambda r: _edit(r / "run.json", lambda m: {**m, "model": 5}), "'model' must be the checkpoint's file name"),
    (lambda r: _edit(r / "run.json", lambda m: {**m, "num_timesteps": "lots"}),
     "'num_timesteps' must be a whole number of steps, got 'lots'"),
    (lambda r: (r / "team" / "manifest.json").write_text("[]"), "team/manifest.json: not a team manifest"),
    (lambda r: (r / "run.json").write_text("{"), "run.json: not valid JSON (Expecting"),
])
def test_a_damaged_run_folder_is_named_in_one_line(tmp_path, capsys, damage, message):
    run = shutil.copytree(ROOT / "checkpoints" / "aen_td3", tmp_path / "run")
    damage(run)
    assert main(["evaluate", str(run), "--set", "horizon=2"]) == 2
    line = one_error_line(capsys)
    assert message in line and str(run) in line


def test_human_rendering_is_refused_for_the_centralized_team(capsys):
    assert main(["evaluate", str(ROOT / "checkpoints" / "td3"), "--set", "render_mode=human"]) == 2
    assert "render_mode must be None or 'rgb_array', got 'human'" in one_error_line(capsys)


@pytest.mark.skipif(not sys.platform.startswith("linux") or not Path("/sys").is_dir(), reason="needs Linux's /sys")
def test_an_unwritable_destination_is_refused_before_the_work(capsys):
    # /sys takes no new files, not even root's: the error comes before the evaluation, not after it
    assert main(["evaluate", str(ROOT / "checkpoints" / "td3"), "--json", "/sys/sb3_aen_eval.json"]) == 2
    assert "cannot write /sys/sb3_aen_eval.json: /sys does not take new files" in one_error_line(capsys)
    assert main(["share", str(ROOT / "checkpoints" / "td3"), "--out", "/sys/sb3_aen_share"]) == 2
    assert "cannot write or read /sys/" in one_error_line(capsys)


def test_a_bare_ctrl_c_says_it_was_interrupted(monkeypatch, capsys):
    import sb3_aen.cli as cli

    def interrupted(args):
        raise KeyboardInterrupt()

    monkeypatch.setattr(cli, "_share", interrupted)
    assert cli.main(["share", "x", "--out", "y"]) == cli.EXIT_INTERRUPTED
    assert capsys.readouterr().err.strip() == "sb3-aen: interrupted (Ctrl-C)"
