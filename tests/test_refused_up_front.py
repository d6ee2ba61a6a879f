"""Input that used to be accepted silently, or refused only after the arms were connected (issue 28, "silently
wrong"): each is refused in one line before anything is built, connected or written."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from sb3_aen.cli import main as cli_main
from sb3_aen.deploy.cli import main as deploy_main
from tests.test_deploy_cli import team_export, zips  # noqa: F401 - fixtures: a small exported team
from tests.test_deploy_ur import patch_ur_backend

ROOT = Path(__file__).resolve().parents[1]


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ("error: " in err[0]), err
    return err[0]


@pytest.mark.parametrize("argv, message", [
    (["--delta", "0.01", "0.5"], "--delta: stage 2's 0.5 m is looser than stage 1's 0.01 m; a fine-tune tightens"),
    (["--delta", "0.03"], "--delta: stage 1's 0.03 m is looser than the run's own 0.02 m"),
    (["--delta", "0.015", "0.01", "--force-limit", "20", "30"], "--force-limit: stage 2's 30 N is looser than stage 1's 20 N"),
    (["--refill-steps", "-5"], "expected a whole number >= 0, got '-5'"),
])
def test_finetune_refuses_a_loosening_stage_and_a_negative_refill(tmp_path, capsys, argv, message):
    out = tmp_path / "ft"
    try:
        rc = cli_main(["finetune", str(ROOT / "checkpoints" / "aen_td3"), "--timesteps", "10", "--out", str(out), *argv])
    except SystemExit as exc:  # argparse's own refusal (a bad --refill-steps)
        rc = exc.code
    assert rc == 2 and message in capsys.readouterr().err
    assert not out.exists()


def test_the_same_controller_spelled_two_ways_is_refused(team_export, monkeypatch, capsys):  # noqa: F811
    connected = patch_ur_backend(monkeypatch)
    assert deploy_main(["deploy", str(team_export), "--ur", "left=10.0.0.1", "right=10.0.0.01",
                        "--gripper-delta", "off"]) == 2
    assert "the same IP 10.0.0.1" in one_error_line(capsys) and connected == []


def test_a_rate_that_is_no_multiple_is_refused_before_connecting(team_export, monkeypatch, capsys):  # noqa: F811
    connected = patch_ur_backend(monkeypatch)
    assert deploy_main(["deploy", str(team_export), "--ur", "left=10.0.0.1", "right=10.0.0.2", "--gripper-delta", "off",
                        "--rate", "18"]) == 2
    assert "not a whole multiple" in one_error_line(capsys) and connected == []


def test_an_export_edited_down_to_one_arm_is_refused(team_export, tmp_path, monkeypatch, capsys):  # noqa: F811
    export = shutil.copytree(team_export, tmp_path / "exp")
    manifest = json.loads((export / "manifest.json").read_text())
    manifest["policies"] = [p for p in manifest["policies"] if p["name"] == "left"]
    manifest["arms"] = {"left": manifest["arms"]["left"]}
    (export / "manifest.json").write_text(json.dumps(manifest))
    connected = patch_ur_backend(monkeypatch)
    assert deploy_main(["deploy", str(export), "--ur", "left=10.0.0.1", "right=10.0.0.2", "--gripper-delta", "off"]) == 2
    line = one_error_line(capsys)
    assert "the export commands ['left'] but the cell has ['left', 'right']: right would be held still" in line
    assert connected == []
    assert deploy_main(["deploy", str(export), "--sim", "--out", str(tmp_path / "o")]) == 2
    assert "right would be held still" in one_error_line(capsys) and not (tmp_path / "o").exists()


def test_an_export_whose_policies_command_one_arm_of_two_is_refused(team_export, tmp_path, monkeypatch, capsys):  # noqa: F811
    """Issue 40 item 7: `policies` cut down to left's while `arms` keeps both deployed with right held still."""
    export = shutil.copytree(team_export, tmp_path / "exp")
    manifest = json.loads((export / "manifest.json").read_text())
    manifest["policies"] = [p for p in manifest["policies"] if p["name"] == "left"]
    assert sorted(manifest["arms"]) == ["left", "right"]  # the cell still lists both arms
    (export / "manifest.json").write_text(json.dumps(manifest))
    connected = patch_ur_backend(monkeypatch)
    assert deploy_main(["deploy", str(export), "--ur", "left=10.0.0.1", "right=10.0.0.2", "--gripper-delta", "off"]) == 2
    line = one_error_line(capsys)
    assert "the export commands ['left'] but the cell has ['left', 'right']: right would be held still" in line
    assert connected == []
    assert deploy_main(["deploy", str(export), "--sim", "--out", str(tmp_path / "o")]) == 2
    assert "right would be held still" in one_error_line(capsys) and not (tmp_path / "o").exists()


def test_more_starts_than_the_bank_holds_are_refused(capsys):
    """`evaluate --starts 260` used to judge starts 0-3 twice (start s is bank entry s % 256)."""
    assert cli_main(["evaluate", str(ROOT / "checkpoints" / "aen_td3"), "--starts", "260"]) == 2
    assert "--starts 260: the bank holds 256 perturbed starts; give at most 256" in one_error_line(capsys)


def test_swapped_agent_zips_are_refused_on_load_and_export(tmp_path):
    """A team whose two zips were swapped used to evaluate and export each agent's policy as the other's."""
    import os

    from sb3_aen.export import ExportError, export_team
    from sb3_aen.multiagent import checkpoint as team_ckpt
    from sb3_aen.workflows import train_run

    small = {"learning_starts": 20, "batch_size": 16, "policy_kwargs": {"net_arch": [8]}}
    run = train_run("aen_td3", 0, 40, tmp_path / "r", env="cooperative", model_kwargs=small, eval_freq=0)
    team = run / "team"
    manifest = team_ckpt.read_manifest(team)
    assert all(len(e["sha256"]) == 64 for e in manifest["files"].values())
    team_ckpt.verify_team_files(team)  # as saved: fine
    a, b = (team / manifest["files"][x]["model"] for x in manifest["agents"])
    os.rename(a, tmp_path / "x.zip")
    os.rename(b, a)
    os.rename(tmp_path / "x.zip", b)
    with pytest.raises(ValueError, match=r"is not agent 'agent_0''s model the manifest recorded: it is agent 'agent_1''s"):
        team_ckpt.load_team(team, load_replay_buffers=False)
    with pytest.raises(ExportError, match="swapped files"):
        export_team({"agent_0": a, "agent_1": b}, tmp_path / "exp", parity_samples=0)
    assert not (tmp_path / "exp").exists()
