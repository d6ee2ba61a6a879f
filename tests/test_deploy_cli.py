"""`sb3-aen export` / `sb3-aen deploy` handlers: happy paths and one-line errors for bad input."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
import torch as th
from stable_baselines3 import TD3

from sb3_aen.deploy import TeamPolicy, load_manifest
from sb3_aen.deploy.cli import add_deploy_parser, add_export_parser, main

th.set_num_threads(1)


@pytest.fixture(scope="module")
def zips(tmp_path_factory):
    from gymnasium import spaces

    from tests.test_export import _ArmView

    try:
        from sb3_aen import AENTD3
        from sb3_aen.common.layout import ObservationLayout
    except Exception as exc:
        pytest.skip(f"sb3_aen.AENTD3 is not importable yet: {exc}")
    folder = tmp_path_factory.mktemp("run")
    (folder / "models").mkdir()
    for agent in ("left", "right"):
        AENTD3("MlpPolicy", _ArmView(), observation_layout=ObservationLayout.consecutive(6, [6]),
               partner_action_space=spaces.Box(-0.04, 0.04, shape=(3,), dtype=np.float32),
               policy_kwargs=dict(net_arch=[16]), device="cpu").save(folder / "models" / f"{agent}.zip")
    TD3("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[8]), device="cpu").save(folder / "pendulum.zip")
    return folder


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def test_parsers_mount_on_any_subparsers():
    parser = argparse.ArgumentParser(prog="sb3-aen")
    sub = parser.add_subparsers(dest="command")
    add_export_parser(sub)
    add_deploy_parser(sub)
    args = parser.parse_args(["export", "RUN", "--out", "DIR"])
    assert args.func.__name__ == "run_export" and args.out == "DIR"
    args = parser.parse_args(["deploy", "DIR", "--sim"])
    assert args.func.__name__ == "run_deploy" and args.sim and not args.no_interp


def test_export_team_run_folder(zips, tmp_path, capsys):
    assert main(["export", str(zips), "--out", str(tmp_path / "exp")]) == 0
    assert "exported left, right" in capsys.readouterr().out
    m = load_manifest(tmp_path / "exp")
    assert [p.name for p in m.policies] == ["left", "right"] and m.policy_rate_hz == 4.0
    assert TeamPolicy(tmp_path / "exp").layout.size == 6


def test_export_single_zip_generic_fields(zips, tmp_path):
    assert main(["export", str(zips / "pendulum.zip"), "--out", str(tmp_path / "p")]) == 0
    (p,) = load_manifest(tmp_path / "p").policies
    assert p.name == "team" and [f.name for f in p.observation_fields] == ["obs"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["export", "{tmp}/nope", "--out", "{tmp}/x"], "no such file or folder"),
        (["export", "{zips}/pendulum.zip", "--out", "{zips}"], "is or holds the checkpoint"),
        (["export", "{zips}/pendulum.zip", "--out", "{zips}", "--overwrite"], "is or holds the checkpoint"),
        (["export", "{zips}/models/left.zip", "--out", "{tmp}/x"],
         "left.zip is one agent of a team run; export the team folder instead"),
        (["deploy", "{tmp}", "--sim"], "not an export folder"),
        (["deploy", "--sim"], "an export folder is required"),
        (["deploy", "{tmp}", "--sim", "--scripted"], "either an export folder or --scripted"),
        (["deploy", "--ur", "left=1.2.3.4", "--scripted"], "only in the simulator"),
        (["deploy", "--sim", "--scripted", "--policy-steps", "0"], "--policy-steps must be positive"),
        (["deploy", "--sim", "--scripted", "--max-delta", "-1"], "--max-delta must be a positive, finite number of rad/s"),
        (["deploy", "--sim", "--scripted", "--rate", "18"], "not a whole multiple"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(zips, tmp_path, capsys, argv, message):
    argv = [a.format(tmp=tmp_path, zips=zips) for a in argv]
    assert main(argv) == 2
    assert message in _one_error_line(capsys)


def test_team_folder_missing_an_agent(zips, tmp_path, capsys):
    (tmp_path / "left.zip").write_bytes((zips / "models" / "left.zip").read_bytes())
    assert main(["export", str(tmp_path), "--out", str(tmp_path / "x")]) == 2
    assert "missing right.zip" in _one_error_line(capsys)
    assert not (tmp_path / "x").exists()


@pytest.fixture(scope="module")
def team_export(zips, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli_export") / "exp"
    assert main(["export", str(zips), "--out", str(out), "--parity-samples", "0"]) == 0
    return out


def test_export_of_one_team_member_zip_is_refused_unless_generic(zips, tmp_path, capsys):
    assert main(["export", str(zips / "models" / "right.zip"), "--out", str(tmp_path / "x")]) == 2
    line = _one_error_line(capsys)
    assert f"export the team folder instead (`sb3-aen export {zips / 'models'} --out ...`" in line
    assert not (tmp_path / "x").exists()
    assert main(["export", str(zips / "models" / "right.zip"), "--out", str(tmp_path / "g"), "--fields", "generic",
                 "--parity-samples", "0"]) == 0
    assert [p.name for p in load_manifest(tmp_path / "g").policies] == ["right"]


def test_damaged_checkpoint_on_export_is_one_line_and_exit_2(zips, tmp_path, capsys):
    from tests.test_export import _damaged_zip

    bad = _damaged_zip(zips / "pendulum.zip", tmp_path / "model.zip")
    assert main(["export", str(bad), "--out", str(tmp_path / "x")]) == 2
    assert "model.zip: cannot load this TD3 checkpoint" in _one_error_line(capsys)
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("content, message", [
    (b"\x08\x07garbage" * 20, "left.onnx: policy 'left': not a loadable ONNX graph"),
    ((12, 4), "policy 'left': left.onnx output 'action' has shape [batch, 4], but the manifest's action fields sum to 3"),
])
def test_bad_graph_on_deploy_is_one_line_and_exit_2(team_export, tmp_path, capsys, content, message):
    import shutil

    from tests.test_export import replace_graph

    out = shutil.copytree(team_export, tmp_path / "exp")
    replace_graph(out, "left", content)
    assert main(["deploy", str(out), "--sim"]) == 2
    assert message in _one_error_line(capsys)


@pytest.mark.parametrize("duration", ["inf", "nan", "-1", "0"])
def test_bad_duration_is_refused_before_connecting(team_export, monkeypatch, capsys, duration):
    import sb3_aen.deploy.robots as robots
    from tests.test_deploy import FakeRTDE

    calls, real = [], robots.URBackend

    def fake(hosts):
        def factory(host):
            calls.append(host)
            return FakeRTDE(host, [])

        return real(hosts, control_factory=factory, receive_factory=factory)

    monkeypatch.setattr(robots, "URBackend", fake)
    argv = ["deploy", str(team_export), "--ur", "left=10.0.0.1", "right=10.0.0.2", "--duration", duration,
            "--out", str(team_export.parent / "ur_runs")]
    assert main(argv) == 2
    assert f"--duration must be a positive, finite number of seconds, got {float(duration)}" in _one_error_line(capsys)
    assert calls == []  # refused before any arm was connected
