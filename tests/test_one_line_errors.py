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


# -- issue 40, round three ----------------------------------------------------------------------------------
def _flip_a_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def test_share_of_a_damaged_zip_names_the_mismatch(tmp_path, capsys):
    """Issue 40 item 12: `share` of a team whose zip has one flipped byte ended in `zipfile.BadZipFile: Bad CRC-32`
    (evaluate, export, finetune and --resume name the SHA-256 mismatch); a centralized model.zip, which has no digest,
    is named as damaged."""
    from sb3_aen.workflows import train_run

    small = {"learning_starts": 20, "batch_size": 16, "policy_kwargs": {"net_arch": [8]}}
    team = train_run("aen_td3", 0, 30, tmp_path / "team", env="cooperative", model_kwargs=small, eval_freq=0)
    _flip_a_byte(team / "team" / "agent_1.zip")
    assert main(["share", str(team), "--out", str(tmp_path / "shared")]) == 2
    line = one_error_line(capsys)
    assert "agent_1.zip is not agent 'agent_1''s model the manifest recorded: changed after the team was saved" in line
    assert not (tmp_path / "shared").exists()
    td3 = shutil.copytree(ROOT / "checkpoints" / "td3", tmp_path / "td3")
    _flip_a_byte(td3 / "model.zip")
    assert main(["share", str(td3), "--out", str(tmp_path / "shared")]) == 2
    assert "model.zip: not a readable model zip" in one_error_line(capsys)
    assert not (tmp_path / "shared").exists()


def test_an_aen_tqc_run_without_sb3_contrib_names_the_extra(tmp_path, monkeypatch, capsys):
    """Issue 40 item 14: evaluate, video and plot of an AEN-TQC run without sb3-contrib ended in a ModuleNotFoundError
    traceback; train, finetune and seeds give the one line of the missing extra. sb3-contrib is hidden as
    tests/test_registry.py hides it (``sys.modules[name] = None``: the import machinery then raises
    ModuleNotFoundError, as on an install without it)."""
    pytest.importorskip("sb3_contrib")
    run = tmp_path / "tqc"
    assert main(["train", "--algo", "aen_tqc", "--timesteps", "20", "--out", str(run), "--eval-freq", "0",
                 "--no-progress-bar", "--set", "learning_starts=10", "batch_size=8", "policy_kwargs=dict(net_arch=[8])",
                 "env_kwargs.physics=fast", "env_kwargs.horizon=10"]) == 0
    capsys.readouterr()
    for name in [m for m in sys.modules if m == "sb3_contrib" or m.startswith(("sb3_contrib.", "sb3_aen.aen_tqc",
                                                                                  "sb3_aen.aen_crossq"))]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "sb3_contrib", None)
    hint = "AEN-TQC needs sb3_contrib, which is not installed: pip install 'sb3-aen[contrib]'"
    for argv in (["evaluate", str(run), "--json", str(tmp_path / "ev.json")],
                 ["video", str(run), "--out", str(tmp_path / "v.gif"), "--max-steps", "2", "--width", "32",
                  "--height", "24"],
                 ["plot", str(run), "--out", str(tmp_path / "figures")]):
        assert main(argv) == 2, argv
        assert one_error_line(capsys).endswith(hint), argv
    assert not (tmp_path / "ev.json").exists() and not (tmp_path / "v.gif").exists()
    assert not (tmp_path / "figures").exists() or not any((tmp_path / "figures").iterdir())
