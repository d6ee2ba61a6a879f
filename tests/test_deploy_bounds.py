"""What the controller sends stays inside the export: every call's output width, the manifest's action bounds
(issue 28, items 8 and 9). Real onnxruntime on real (small) exports; the robot is a kinematic dry run.
"""

from __future__ import annotations

import hashlib
import json
import shutil

import numpy as np
import pytest

from sb3_aen.deploy import KinematicBackend, TeamPolicy, build_controller
from sb3_aen.deploy.cli import main
from sb3_aen.deploy.manifest import ManifestError
from tests.test_deploy import Q0, FakeClock
from tests.test_deploy_cli import team_export, zips  # noqa: F401 - fixtures: a small exported team

onnx = pytest.importorskip("onnx")


def _width_changing_graph(obs_dim: int) -> bytes:
    """``action = obs[:, :k]`` with k = 3 for a zero observation and 4 once any input exceeds 0.5."""
    from onnx import TensorProto, helper

    nodes = [
        helper.make_node("ReduceMax", ["obs"], ["m"], keepdims=0),
        helper.make_node("Constant", [], ["half"], value=helper.make_tensor("h", TensorProto.FLOAT, [], [0.5])),
        helper.make_node("Greater", ["m", "half"], ["g"]),
        helper.make_node("Cast", ["g"], ["gi"], to=TensorProto.INT64),
        helper.make_node("Constant", [], ["three"], value=helper.make_tensor("t", TensorProto.INT64, [], [3])),
        helper.make_node("Add", ["gi", "three"], ["e"]),
        helper.make_node("Constant", [], ["shape1"], value=helper.make_tensor("s", TensorProto.INT64, [1], [1])),
        helper.make_node("Reshape", ["e", "shape1"], ["ends"]),
        helper.make_node("Constant", [], ["starts"], value=helper.make_tensor("z", TensorProto.INT64, [1], [0])),
        helper.make_node("Constant", [], ["axes"], value=helper.make_tensor("a", TensorProto.INT64, [1], [1])),
        helper.make_node("Slice", ["obs", "starts", "ends", "axes"], ["action"]),
    ]
    graph = helper.make_graph(
        nodes, "width_changes",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", obs_dim])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", "width"])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    return model.SerializeToString()


def _edit_manifest(folder, edit):
    path = folder / "manifest.json"
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def _dry_run(export, ticks=40):
    backend = KinematicBackend({"left": Q0, "right": Q0}, virtual_time=True)
    loop, _log = build_controller(export, backend)
    clock = FakeClock()
    loop.clock, loop.sleep = clock, clock.sleep
    return loop.run(max_ticks=ticks), backend


def test_a_graph_whose_width_depends_on_its_input_is_stopped_on_the_first_wrong_call(team_export, tmp_path):  # noqa: F811
    export = shutil.copytree(team_export, tmp_path / "exp")
    graph = _width_changing_graph(12)
    (export / "left.onnx").write_bytes(graph)
    _edit_manifest(export, lambda d: d["policies"][0].update(onnx_sha256=hashlib.sha256(graph).hexdigest()))
    team = TeamPolicy(export)  # the load-time probe (a zero observation) sees 3 outputs: it loads
    rep, backend = _dry_run(team)
    assert rep.safe_stopped and rep.ticks == 0 and backend.sent == []
    assert rep.end_reason.startswith("policy_bad_output: policy 'left' returned an output of shape [1, 4]")


def test_commands_never_leave_the_manifests_bounds(team_export, tmp_path):  # noqa: F811
    export = shutil.copytree(team_export, tmp_path / "exp")

    def tighten(data):
        for p in data["policies"]:
            p["action"]["low"] = [-0.001] * 3
            p["action"]["high"] = [0.001] * 3

    _edit_manifest(export, tighten)
    team = TeamPolicy(export)
    raw = np.concatenate([p(np.full(p.obs_dim, 0.3, np.float32)) for p in team.policies])
    assert np.abs(raw).max() > 0.001  # the graphs themselves command more than the edited bounds
    rep, backend = _dry_run(team)
    sent = np.array([np.concatenate([c["left"], c["right"]]) for c in backend.sent])
    assert rep.ticks == 40 and np.abs(sent).max() <= 0.001 + 1e-12


def test_nan_stays_a_stop_through_the_clip():
    low, high = np.full(3, -0.04), np.full(3, 0.04)
    assert np.isnan(np.clip(np.array([np.nan, 1.0, -1.0]), low, high)[0])


@pytest.mark.parametrize("flag", ["--max-velocity", "--max-delta"])
def test_limits_above_the_manifests_bound_are_refused(team_export, tmp_path, capsys, flag):  # noqa: F811
    assert main(["deploy", str(team_export), "--sim", flag, "100", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: {flag} 100 rad/s is above the manifest's action bound 0.04 rad/s: the controller never "
                   "sends more than the policy was trained to command"]
    assert not (tmp_path / "o").exists()


def test_default_limits_follow_a_tighter_manifest(team_export, tmp_path):  # noqa: F811
    import argparse

    from sb3_aen.deploy.cli import _limits, add_deploy_parser

    export = shutil.copytree(team_export, tmp_path / "exp")
    _edit_manifest(export, lambda d: [p["action"].update(low=[-0.01] * 3, high=[0.01] * 3) for p in d["policies"]])
    sub = argparse.ArgumentParser().add_subparsers()
    add_deploy_parser(sub)
    limits = _limits(sub.choices["deploy"].parse_args([str(export), "--sim"]))
    assert limits.max_velocity == 0.01 and limits.max_delta == 0.01
    limits = _limits(sub.choices["deploy"].parse_args([str(team_export), "--sim"]))
    assert limits.max_velocity == 0.04 and limits.max_delta == 0.02


def test_a_tampered_graph_without_a_matching_sha_is_still_refused(team_export, tmp_path):  # noqa: F811
    export = shutil.copytree(team_export, tmp_path / "exp")
    (export / "left.onnx").write_bytes(_width_changing_graph(12))
    with pytest.raises(ManifestError, match="SHA-256 does not match"):
        TeamPolicy(export)
