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


@pytest.mark.parametrize("arms_too", [True, False], ids=["arms_edited_too", "only_policies_edited"])
def test_an_export_whose_policies_command_one_arm_of_two_is_refused(team_export, tmp_path, monkeypatch, capsys,  # noqa: F811
                                                                    arms_too):
    """`policies` cut down to left's deployed with right held still, whether or not `arms` was cut too (issue 40
    item 7: the check read `arms`, so an export that kept both there went through)."""
    export = shutil.copytree(team_export, tmp_path / "exp")
    manifest = json.loads((export / "manifest.json").read_text())
    manifest["policies"] = [p for p in manifest["policies"] if p["name"] == "left"]
    if arms_too:
        manifest["arms"] = {"left": manifest["arms"]["left"]}
    else:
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
    from sb3_aen.multiagent import team_checkpoint as team_ckpt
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


# -- issue 40, round three: silently wrong inputs ------------------------------------------------------------
def _train_cooperative(tmp_path, *argv):
    out = tmp_path / "run"
    try:
        rc = cli_main(["train", "--algo", "td3", "--env", "cooperative", "--timesteps", "10", "--out", str(out),
                       "--eval-freq", "0", "--no-progress-bar", *argv])
    except SystemExit as exc:  # argparse's own refusal
        rc = exc.code
    return rc, out


@pytest.mark.parametrize("setting, message", [
    ("batch_size=0", "batch_size must be a whole number >= 1, got 0"),
    ("buffer_size=-1", "buffer_size must be a whole number >= 1, got -1"),
    ("buffer_size=1.5", "buffer_size must be a whole number >= 1, got 1.5"),
    ("learning_starts=-1", "learning_starts must be a whole number >= 0, got -1"),
    ("gamma=2", "gamma must be a finite number in [0, 1], got 2"),
    ("tau=0", "tau must be a finite number in (0, 1], got 0"),
    ("tau=.nan", "tau must be a finite number in (0, 1], got nan"),
    ("learning_rate=-1e-3", "learning_rate must be a finite number > 0, got -0.001"),
    ("learning_rate=.inf", "learning_rate must be a finite number > 0, got inf"),
    ("noise_std=.nan", "noise_std must be a finite number >= 0, got nan"),
    ("policy_delay=0", "policy_delay must be a whole number >= 1, got 0"),
    ("gradient_steps=0", "gradient_steps must be a whole number >= 1 (or -1: one per env step), got 0"),
    ("train_freq=0", "train_freq must be a whole number >= 1, got 0"),
    ("target_policy_noise=-0.2", "target_policy_noise must be a finite number >= 0, got -0.2"),
    ("policy_kwargs=dict(net_arch=[-5])", "policy_kwargs net_arch: layer sizes must be whole numbers >= 1, got [-5]"),
    ("policy_kwargs=[64, 64]", "policy_kwargs must be a dict (e.g. dict(net_arch=[64, 64])), got [64, 64]"),
])
def test_a_hyperparameter_out_of_its_range_is_refused_before_training(tmp_path, capsys, setting, message):
    """Issue 40 items 9 and 16: batch_size=0, buffer_size=-1, gamma=2 used to train to status 0; net_arch=[-5] ended in
    torch's "negative dimension", a list as policy_kwargs in an AttributeError; tau=.nan surfaced mid-training as "action
    for 'left' contains NaN or inf", naming no option, and left the run marked running at 0 steps."""
    rc, out = _train_cooperative(tmp_path, "--set", setting)
    assert rc == 2 and message in one_error_line(capsys)
    assert not out.exists()


def test_a_run_that_fails_is_not_left_marked_running(tmp_path, monkeypatch):
    """Issue 40 item 16: training that raises marks the run ``failed`` with the error, not ``running`` (what a killed
    run says, and what `seeds --resume` would wait on or resume)."""
    from stable_baselines3.common.callbacks import BaseCallback

    from sb3_aen.workflows import training

    class Fails(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps >= 5:
                raise ValueError("action for 'left' contains NaN or inf")
            return True

    real = training._callbacks

    def failing(*args, **kwargs):
        cbs, evaluator = real(*args, **kwargs)
        return [*cbs, Fails()], evaluator

    monkeypatch.setattr(training, "_callbacks", failing)
    rc, out = _train_cooperative(tmp_path)
    assert rc == 2
    manifest = json.loads((out / "run.json").read_text())
    assert manifest["status"] == "failed" and manifest["num_timesteps"] == 5
    assert manifest["error"] == "ValueError: action for 'left' contains NaN or inf"


def test_compile_update_without_a_compiler_or_with_a_file_for_its_cache_is_one_line(tmp_path, monkeypatch, capsys):
    """Issue 40 item 13: no C++ compiler on the PATH used to end in a RuntimeError traceback; TORCHINDUCTOR_CACHE_DIR
    naming a file in "[Errno 17] File exists", naming neither the variable nor the option."""
    empty = tmp_path / "bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.delenv("CXX", raising=False)
    rc, out = _train_cooperative(tmp_path, "--set", "compile_update=true")
    assert rc == 2 and "compile_update=true: no C++ compiler (g++, c++ or clang++) on the PATH" in one_error_line(capsys)
    assert not out.exists()
    monkeypatch.undo()
    (tmp_path / "cache").write_text("not a folder")
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", str(tmp_path / "cache" / "inductor"))
    rc, out = _train_cooperative(tmp_path, "--set", "compile_update=true")
    cache = tmp_path / "cache" / "inductor"
    assert rc == 2 and f"compile_update=true: TORCHINDUCTOR_CACHE_DIR={cache} is not a folder" in one_error_line(capsys)
    assert not out.exists()


@pytest.mark.parametrize("argv, message", [
    (["--seeds", "0-100000000000"], "--seeds 0-100000000000: more than 10000 seeds; run them in batches"),
    (["--seeds", str(2**70)], f"--seeds: a seed is a whole number from 0 to 2147483647 (2**31 - 1), got {2**70}"),
])
def test_an_unbounded_seed_range_and_a_seed_past_numpy_are_refused_up_front(tmp_path, capsys, argv, message):
    """Issue 40 item 15: 0-100000000000 used to end in a MemoryError traceback, 2**70 in numpy's error once training
    had started."""
    out = tmp_path / "seeds"
    assert cli_main(["seeds", "--algo", "td3", "--env", "cooperative", "--timesteps", "10", "--out", str(out),
                     *argv]) == 2
    assert message in one_error_line(capsys) and not out.exists()
    rc, run = _train_cooperative(tmp_path, "--seed", str(2**70))
    assert rc == 2 and "--seed: a seed is a whole number from 0 to 2147483647" in one_error_line(capsys)
    assert not run.exists()


def test_a_resume_refuses_what_it_cannot_change_and_applies_a_new_total(tmp_path, monkeypatch, capsys):
    """Issue 40 item 8: `train --resume RUN` used to ignore --set, --timesteps, --algo and --backend without a word
    (trained on as td3, mujoco, past the --timesteps given; --set compile_update=true ran eager)."""
    from sb3_aen.workflows.runs import read_run
    from tests.test_workflows import _interrupted_at_40_of_80

    run = _interrupted_at_40_of_80(tmp_path, monkeypatch, "td3", tmp_path / "r")
    before = (run / "run.json").read_text()
    resume = ["train", "--resume", str(run), "--no-progress-bar"]
    assert cli_main([*resume, "--timesteps", "250", "--algo", "itd3", "--backend", "robosuite",
                     "--set", "learning_rate=0.5"]) == 2
    line = one_error_line(capsys)
    assert ("--algo itd3, --backend robosuite, --set learning_rate=0.5 cannot change on a resume" in line
            and "only --timesteps, --eval-freq and --eval-episodes apply" in line), line
    assert cli_main([*resume, "--set", "compile_update=true"]) == 2
    assert "--set compile_update=True cannot change on a resume" in one_error_line(capsys)
    assert cli_main([*resume, "--seed", "3", "--env", "two_arm_lift", "--out", str(tmp_path / "elsewhere")]) == 2
    assert "--env two_arm_lift, --seed 3, --out " in one_error_line(capsys)
    assert cli_main([*resume, "--timesteps", "30"]) == 2  # fewer than the 40 steps it has
    assert f"--timesteps 30: {run} already has 40 steps; give more to continue it" in one_error_line(capsys)
    assert (run / "run.json").read_text() == before  # every refusal left the run as it was
    # what the run already has is no change; a longer --timesteps is applied, and said
    assert cli_main([*resume, "--timesteps", "100", "--algo", "td3", "--env", "cooperative", "--seed", "0",
                     "--set", "learning_starts=50"]) == 0
    assert f"resuming {run} to 100 steps (--timesteps; it was to stop at 80)" in capsys.readouterr().out
    info = read_run(run)
    assert info.status == "complete" and info.num_timesteps == 100 and info.manifest["timesteps"] == 100
    assert info.config["timesteps"] == 100


@pytest.fixture(scope="module")
def small_team_run(tmp_path_factory):
    """A team run as `sb3-aen train` writes it today (its manifest records each zip's SHA-256 and actor_view)."""
    from sb3_aen.workflows import train_run

    small = {"learning_starts": 20, "batch_size": 16, "policy_kwargs": {"net_arch": [8]}}
    return train_run("aen_td3", 0, 40, tmp_path_factory.mktemp("team") / "r", env="cooperative", model_kwargs=small,
                     eval_freq=0)


@pytest.mark.parametrize("edit, message", [
    (lambda views: {a: ("local" if v == "own" else "own") for a, v in views.items()}, "but agent 'agent_0''s model was "
     "saved with actor_view="),
    (lambda views: {**views, "agent_1": "bogus"}, "actor_views['agent_1'] is 'bogus' but agent 'agent_1''s model"),
    (lambda views: None, "actor_views is missing or not a mapping of agents (got None)"),
])
def test_a_team_manifest_whose_actor_views_were_edited_is_refused(small_team_run, tmp_path, capsys, edit, message):
    """Issue 40 item 10: the manifest's actor_views set to another view, to 'bogus' or removed used to evaluate and
    export (the zip's view used); it is checked against the zips, as their SHA-256 is."""
    run = shutil.copytree(small_team_run, tmp_path / "run")
    manifest_file = run / "team" / "manifest.json"
    manifest = json.loads(manifest_file.read_text())
    views = edit(manifest["actor_views"])
    if views is None:
        del manifest["actor_views"]
    else:
        manifest["actor_views"] = views
    manifest_file.write_text(json.dumps(manifest))
    assert cli_main(["evaluate", str(run), "--json", str(tmp_path / "ev.json")]) == 2
    assert message in one_error_line(capsys)
    # a team of any agent names exports from its run folder (issue 39), as the lift's do
    assert cli_main(["export", str(run), "--out", str(tmp_path / "exp"), "--parity-samples", "0"]) == 2
    assert message in one_error_line(capsys) and not (tmp_path / "exp").exists()
