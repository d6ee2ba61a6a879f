"""The ``sb3-aen`` command through ``main([...])`` (and once through the console script): every subcommand on tiny
budgets, and bad input: one ``error:`` line on stderr, exit status 2, nothing overwritten."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch as th

from sb3_aen.cli import build_parser, main

th.set_num_threads(1)

TINY = ["--set", "learning_starts=20", "batch_size=16", "buffer_size=1000", "policy_kwargs=dict(net_arch=[16])"]
LIFT_TINY = [*TINY, "env_kwargs.horizon=8"]


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "error:" in err[0]
    return err[0]


@pytest.fixture(scope="module")
def lift_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "td3"
    rc = main(
        [
            "train",
            "--algo",
            "td3",
            "--timesteps",
            "24",
            "--out",
            str(out),
            "--eval-freq",
            "12",
            "--no-progress-bar",
            *LIFT_TINY,
        ]
    )
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def coop_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "aen"
    rc = main(
        [
            "train",
            "--algo",
            "aen_td3",
            "--env",
            "cooperative",
            "--timesteps",
            "100",
            "--out",
            str(out),
            "--eval-freq",
            "50",
            "--eval-episodes",
            "2",
            "--no-progress-bar",
            *TINY,
        ]
    )
    assert rc == 0
    return out


def test_torch_threads_option(capsys):
    from sb3_aen.cli import build_parser

    for cmd in (["train"], ["finetune", "RUN"]):
        assert build_parser().parse_args(cmd).torch_threads == 1  # one thread unless asked
        assert build_parser().parse_args([*cmd, "--torch-threads", "2"]).torch_threads == 2
        with pytest.raises(SystemExit) as exc:
            main([*cmd, "--torch-threads", "0"])
        assert exc.value.code == 2 and "positive integer" in capsys.readouterr().err


def test_help_lists_every_subcommand(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for cmd in ("train", "finetune", "evaluate", "plot", "video", "seeds", "share", "demo", "export", "deploy"):
        assert cmd in out
    for cmd in ("train", "finetune", "evaluate", "seeds"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        assert "--" in capsys.readouterr().out


def test_train_prints_a_summary_and_writes_the_run(lift_run, capsys):
    run = json.loads((lift_run / "run.json").read_text())
    assert run["status"] == "complete" and run["algo"] == "td3" and run["num_timesteps"] == 24
    assert (lift_run / "model.zip").is_file() and (lift_run / "episodes.csv").is_file()
    cfg = json.loads((lift_run / "config.json").read_text())
    assert cfg["hyperparams"]["learning_starts"] == 20 and cfg["env_kwargs"]["horizon"] == 8


def test_evaluate_prints_a_table_and_writes_json(lift_run, coop_run, capsys, tmp_path):
    assert main(["evaluate", str(lift_run)]) == 0
    out = capsys.readouterr().out
    assert "success" in out and "final height" in out and "max tilt" in out and "safety violations" in out
    result = json.loads((lift_run / "evaluation.json").read_text())
    assert result["episodes"] == 1 and "final_height" in result
    target = tmp_path / "both.json"
    assert main(["evaluate", str(lift_run), str(coop_run), "--episodes", "2", "--json", str(target)]) == 0
    assert len(json.loads(target.read_text())["evaluations"]) == 2


def test_the_evaluation_table_names_the_cooperative_envs_backend_as_numpy(lift_run, coop_run, capsys, tmp_path):
    """Issue 39: the demo's and evaluate's table labelled the numpy cooperative env "mujoco"."""
    assert main(["evaluate", str(lift_run), str(coop_run), "--json", str(tmp_path / "ev.json")]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()]
    backend = {row[0]: row[1] for row in rows if row and row[0] in (str(lift_run), str(coop_run))}
    assert backend == {str(lift_run): "mujoco", str(coop_run): "numpy"}


def test_finetune_plot_video(lift_run, coop_run, tmp_path, capsys):
    ft = tmp_path / "ft"
    assert (
        main(
            [
                "finetune",
                str(lift_run),
                "--delta",
                "0.015",
                "0.01",
                "--timesteps",
                "8",
                "--out",
                str(ft),
                "--refill-steps",
                "4",
                "--eval-freq",
                "0",
                "--no-progress-bar",
            ]
        )
        == 0
    )
    assert "delta 0.015" in capsys.readouterr().out
    assert main(["plot", str(lift_run), str(ft), str(coop_run), "--out", str(tmp_path / "fig"), "--smooth", "1"]) == 0
    assert (tmp_path / "fig" / "learning_curves.png").is_file()
    assert (tmp_path / "fig" / "height_trajectories.png").is_file()
    gif = tmp_path / "ep.gif"
    try:
        rc = main(["video", str(lift_run), "--out", str(gif), "--width", "64", "--height", "48", "--max-steps", "3"])
    except RuntimeError as exc:  # no OpenGL here
        pytest.skip(f"offscreen rendering unavailable: {exc}")
    assert rc == 0 and gif.stat().st_size > 0


def test_export_and_deploy_are_mounted(lift_run, tmp_path, capsys):
    pytest.importorskip("onnxruntime")
    assert main(["export", str(lift_run), "--out", str(tmp_path / "exp"), "--parity-samples", "16"]) == 0
    assert (tmp_path / "exp" / "manifest.json").is_file()
    with pytest.raises(SystemExit):
        main(["deploy", "--help"])
    assert "--sim" in capsys.readouterr().out


# -- bad input ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["train", "--algo", "ppo"], "invalid choice: 'ppo'"),
        (["train", "--algo", "td3", "--backend", "bullet"], "invalid choice: 'bullet'"),
        (["train", "--algo", "td3", "--timesteps", "0"], "positive integer"),
        (["finetune", "somewhere", "--delta", "0"], "delta must be"),
        (["finetune", "somewhere", "--delta", "-0.01"], "delta must be"),
        (["evaluate", "x", "--episodes", "-1"], "positive integer"),
        (["nope"], "invalid choice"),
    ],
)
def test_bad_arguments_give_one_line_and_status_2(argv, match, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert match in _error_line(capsys)


def test_bad_run_folders_give_one_line_and_status_2(lift_run, tmp_path, capsys):
    assert main(["evaluate", str(tmp_path / "missing")]) == 2
    assert "does not exist" in _error_line(capsys)
    broken = tmp_path / "broken"
    shutil.copytree(lift_run, broken)
    (broken / "model.zip").unlink()
    assert main(["evaluate", str(broken)]) == 2
    assert "model.zip is missing" in _error_line(capsys)
    old = tmp_path / "old"
    shutil.copytree(lift_run, old)
    manifest = json.loads((old / "run.json").read_text())
    manifest["format_version"] = 0
    (old / "run.json").write_text(json.dumps(manifest))
    assert main(["finetune", str(old), "--timesteps", "5", "--out", str(tmp_path / "ft")]) == 2
    assert "another sb3-aen version" in _error_line(capsys)
    assert not (tmp_path / "ft").exists()


def test_mismatching_spaces_give_one_line_and_status_2(lift_run, capsys):
    assert main(["evaluate", str(lift_run), "--set", "shared_features=false"]) == 2
    line = _error_line(capsys)
    assert "checkpoint observes Box(1" in line and "the env gives Box(12,)" in line
    assert main(["evaluate", str(lift_run / "model.zip"), "--set", "shared_features=false", "horizon=4"]) == 2
    assert "checkpoint observes" in _error_line(capsys)


def test_existing_run_is_not_overwritten(lift_run, capsys):
    before = {p.name: p.stat().st_mtime_ns for p in lift_run.iterdir()}
    assert main(["train", "--algo", "td3", "--timesteps", "5", "--out", str(lift_run), "--no-progress-bar", *LIFT_TINY]) == 2
    assert "already exists" in _error_line(capsys)
    assert {p.name: p.stat().st_mtime_ns for p in lift_run.iterdir()} == before


def test_bad_hyperparameters_give_one_line(tmp_path, capsys):
    assert main(["train", "--algo", "td3", "--out", str(tmp_path / "r"), "--set", "normalize=true"]) == 2
    assert "normalize" in _error_line(capsys)
    assert main(["train", "--algo", "td3", "--out", str(tmp_path / "r"), "--hyperparams", str(tmp_path / "no.yml")]) == 2
    assert "not found" in _error_line(capsys)
    assert main(["train", "--algo", "aen_td3", "--n-envs", "2", "--out", str(tmp_path / "r"), "--env", "cooperative"]) == 2
    assert "n-envs" in _error_line(capsys)
    assert main(["train", "--algo", "td3", "--out", str(tmp_path / "r"), "--set", "env_kwargs.delta=-1"]) == 2
    assert "delta" in _error_line(capsys)
    assert not (tmp_path / "r").exists()


def test_seeds_summary(tmp_path, capsys):
    rc = main(
        [
            "seeds",
            "--algo",
            "td3",
            "--env",
            "cooperative",
            "--seeds",
            "0-1",
            "--jobs",
            "2",
            "--timesteps",
            "60",
            "--out",
            str(tmp_path),
            "--eval-freq",
            "0",
            *TINY,
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert "of 2 seeds' final checkpoints succeed" in out
    summary = json.loads((tmp_path / "seeds_td3.json").read_text())
    assert summary["n"] == 2 and summary["complete"] == 2


def test_console_script_runs():
    script = Path(sys.executable).with_name("sb3-aen")
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "sb3_aen.cli"]
    res = subprocess.run([*cmd, "train", "--algo", "nope"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and "invalid choice" in res.stderr
    assert build_parser().prog == "sb3-aen"


@pytest.mark.parametrize(("algo", "signame"), [("aen_td3", "SIGINT"), ("td3", "SIGTERM")])
def test_ctrl_c_leaves_a_resumable_checkpoint(tmp_path, algo, signame):
    import signal
    import time

    out = tmp_path / "run"
    script = Path(sys.executable).with_name("sb3-aen")
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "sb3_aen.cli"]
    proc = subprocess.Popen(
        [
            *cmd,
            "train",
            "--algo",
            algo,
            "--env",
            "cooperative",
            "--timesteps",
            "100000",
            "--out",
            str(out),
            "--eval-freq",
            "0",
            "--no-progress-bar",
            *TINY,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not (out / "episodes.csv").is_file():
            time.sleep(0.5)
        time.sleep(1.0)
        proc.send_signal(getattr(signal, signame))
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "resumable checkpoint" in err
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "interrupted" and 0 < run["num_timesteps"] < 100000
    if algo == "td3":
        assert (out / "model.zip").is_file() and (out / "replay_buffer.pkl").is_file()
        return
    team = json.loads((out / "team" / "manifest.json").read_text())
    assert all((out / "team" / entry["replay_buffer"]).is_file() for entry in team["files"].values())


def test_a_local_actor_team_through_train_evaluate_export_and_deploy(tmp_path, capsys):
    """``--set actor_view=local`` reaches every agent's zip and the team manifest; evaluate, video, export and a
    short simulator replay run on it, and the export's manifest says what each actor reads."""
    pytest.importorskip("onnxruntime")
    run = tmp_path / "local"
    argv = ["train", "--algo", "aen_td3", "--timesteps", "24", "--out", str(run), "--eval-freq", "0",
            "--no-progress-bar", *LIFT_TINY, "actor_view=local"]
    assert main(argv) == 0
    manifest = json.loads((run / "team" / "manifest.json").read_text())
    assert manifest["actor_views"] == {"left": "local", "right": "local"}
    assert main(["evaluate", str(run)]) == 0
    gif = tmp_path / "ep.gif"
    try:
        assert main(["video", str(run), "--out", str(gif), "--width", "32", "--height", "24", "--max-steps", "2"]) == 0
    except RuntimeError as exc:  # no OpenGL here: the rest still runs
        print(f"offscreen rendering unavailable: {exc}")
    assert main(["export", str(run), "--out", str(tmp_path / "exp"), "--parity-samples", "16"]) == 0
    policies = json.loads((tmp_path / "exp" / "manifest.json").read_text())["policies"]
    assert [p["observation"]["actor_view"] for p in policies] == ["local", "local"]
    # the lift's shared features are in the actor's input, fed by the controller's estimator
    assert [(f["name"], f["size"]) for f in policies[0]["observation"]["fields"]] == [
        ("left.q", 6), ("right.q", 6), ("shared", 3)]
    out = tmp_path / "deploy"
    # status 1: the replay ran and the untrained team did not lift (2 would be an input error)
    assert main(["deploy", str(tmp_path / "exp"), "--sim", "--policy-steps", "4", "--out", str(out)]) == 1
    (replay,) = json.loads((out / "summary.json").read_text())["runs"]
    assert replay["ticks"] == 20 and replay["end"] == "max_ticks" and not replay["controller_safe_stop"]
    assert "error" not in capsys.readouterr().err
