"""Export of SB3 / AEN-TD3 actors to ONNX: parity with model.predict, manifest content, atomic writes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC, TD3

from sb3_aen.deploy import ManifestError, OnnxPolicy, TeamPolicy, load_manifest
from sb3_aen.deploy.manifest import sha256_file
from sb3_aen.export import ExportError, algorithm_of_zip, export_policy, export_team

th.set_num_threads(1)
N_PARITY = 4000


def _random_obs(space: spaces.Box, n: int, seed: int = 1) -> np.ndarray:
    """In-bounds samples plus wide out-of-bounds ones: the deploy side sees whatever the sensors say."""
    rng = np.random.default_rng(seed)
    inside = rng.uniform(space.low, space.high, size=(n // 2, space.shape[0]))
    wide = rng.normal(0.0, 5.0 * np.maximum(1.0, np.abs(space.high)), size=(n - n // 2, space.shape[0]))
    return np.vstack([inside, wide]).astype(np.float32)


@pytest.fixture(scope="module")
def pendulum_zip(tmp_path_factory) -> Path:
    model = TD3("MlpPolicy", "Pendulum-v1", learning_starts=50, batch_size=32, policy_kwargs=dict(net_arch=[32, 32]),
                seed=0, device="cpu")
    model.learn(120)
    path = tmp_path_factory.mktemp("ckpt") / "pendulum_td3.zip"
    model.save(path)
    return path


def test_td3_parity_with_predict(pendulum_zip, tmp_path):
    out = export_policy(pendulum_zip, tmp_path / "exp", policy_rate_hz=20.0)
    model = TD3.load(pendulum_zip, device="cpu")
    obs = _random_obs(model.observation_space, N_PARITY)
    want, _ = model.predict(obs, deterministic=True)
    policy = OnnxPolicy.from_folder(out)
    got = policy.predict(obs)
    assert got.shape == want.shape == (N_PARITY, 1)
    np.testing.assert_allclose(got, want, atol=1e-5, rtol=0)
    # The wide samples saturate tanh: the rescale must land on the bounds, not beyond.
    assert np.all(got >= -2.0) and np.all(got <= 2.0)
    # Single observations (the controller's hot path) agree with the batch path.
    for i in range(0, N_PARITY, 397):
        np.testing.assert_allclose(policy(obs[i]), want[i], atol=1e-5, rtol=0)


def test_manifest_records_bounds_rate_hash_versions(pendulum_zip, tmp_path):
    out = export_policy(pendulum_zip, tmp_path / "exp", name="pendulum", policy_rate_hz=20.0, extra={"env": "Pendulum-v1"})
    m = load_manifest(out)
    (p,) = m.policies
    assert p.name == "pendulum" and p.onnx == "pendulum.onnx"
    assert p.source["sha256"] == sha256_file(pendulum_zip) and p.source["algorithm"] == "TD3"
    np.testing.assert_array_equal(p.action_low, [-2.0])
    np.testing.assert_array_equal(p.action_high, [2.0])
    assert m.policy_rate_hz == 20.0 and m.extra["env"] == "Pendulum-v1"
    assert {"torch", "stable_baselines3", "onnx_opset", "sb3_aen"} <= set(m.versions)
    assert [f.to_dict() for f in p.observation_fields] == [{"name": "obs", "size": 3}]
    # Only the two files: nothing of the temporary folder is left beside the export.
    assert sorted(x.name for x in out.iterdir()) == ["manifest.json", "pendulum.onnx"]
    assert [x.name for x in out.parent.iterdir()] == ["exp"]


def test_existing_destination_needs_overwrite_and_is_replaced_whole(pendulum_zip, tmp_path):
    out = export_policy(pendulum_zip, tmp_path / "exp", name="a")
    with pytest.raises(ExportError, match="already exists"):
        export_policy(pendulum_zip, out, name="b")
    assert (out / "a.onnx").is_file()
    export_policy(pendulum_zip, out, name="b", overwrite=True)
    assert sorted(x.name for x in out.iterdir()) == ["b.onnx", "manifest.json"]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["exp"]


def test_overwrite_refuses_a_folder_that_is_not_an_export(pendulum_zip, tmp_path):
    (tmp_path / "precious").mkdir()
    (tmp_path / "precious" / "notes.txt").write_text("keep me")
    with pytest.raises(ExportError, match="not an sb3-aen export"):
        export_policy(pendulum_zip, tmp_path / "precious", overwrite=True)
    assert (tmp_path / "precious" / "notes.txt").read_text() == "keep me"


def test_failed_export_leaves_nothing_on_disk(pendulum_zip, tmp_path):
    with pytest.raises(ExportError, match="sum to 5"):
        export_policy(pendulum_zip, tmp_path / "exp", observation_fields=[("a", 2), ("b", 3)])
    assert list(tmp_path.iterdir()) == []


def test_bad_sources_are_named(tmp_path):
    with pytest.raises(ExportError, match="no such checkpoint"):
        export_policy(tmp_path / "missing.zip", tmp_path / "exp")
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"not a zip")
    with pytest.raises(ExportError, match="not an SB3 checkpoint"):
        algorithm_of_zip(junk)
    assert list(x.name for x in tmp_path.iterdir()) == ["junk.zip"]


def test_vecnormalize_statistics_go_to_the_manifest_and_parity_holds(tmp_path):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    venv = VecNormalize(make_vec_env("Pendulum-v1", n_envs=1, seed=0), norm_reward=False, clip_obs=5.0)
    model = TD3("MlpPolicy", venv, learning_starts=50, batch_size=32, policy_kwargs=dict(net_arch=[16]), seed=0,
                device="cpu")
    model.learn(100)
    assert not np.allclose(venv.obs_rms.mean, 0.0)
    venv.save(tmp_path / "vecnormalize.pkl")
    out = export_policy(model, tmp_path / "exp", vec_normalize=tmp_path / "vecnormalize.pkl")
    (p,) = load_manifest(out).policies
    np.testing.assert_allclose(p.normalization.mean, venv.obs_rms.mean)
    assert p.normalization.clip == 5.0
    raw = _random_obs(model.observation_space, 1000)
    want, _ = model.predict(venv.normalize_obs(raw), deterministic=True)
    np.testing.assert_allclose(OnnxPolicy.from_folder(out).predict(raw), want, atol=1e-5, rtol=0)


def test_sac_deterministic_actor_parity(tmp_path):
    model = SAC("MlpPolicy", "Pendulum-v1", learning_starts=50, batch_size=32, policy_kwargs=dict(net_arch=[16]),
                seed=0, device="cpu")
    model.learn(80)
    out = export_policy(model, tmp_path / "exp")
    obs = _random_obs(model.observation_space, 1000)
    want, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(OnnxPolicy.from_folder(out).predict(obs), want, atol=1e-5, rtol=0)


class _ArmView(gym.Env):
    """An agent's view shaped like the two-arm lift: x = (own 6 joints, partner 6 joints), a = 3 velocities."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(-np.pi, np.pi, shape=(12,), dtype=np.float32)
        self.action_space = spaces.Box(-0.04, 0.04, shape=(3,), dtype=np.float32)
        self._rng = np.random.default_rng(0)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._rng.uniform(-1, 1, 12).astype(np.float32), {}

    def step(self, action):
        self.t += 1
        obs = self._rng.uniform(-1, 1, 12).astype(np.float32)
        return obs, float(-np.sum(np.square(action))), False, self.t >= 20, {}


def _aentd3():
    try:
        from sb3_aen import AENTD3
    except Exception as exc:  # another engineer's module; keep this test honest about why it skips
        pytest.skip(f"sb3_aen.AENTD3 is not importable yet: {exc}")
    return AENTD3


@pytest.fixture(scope="module")
def aen_zips(tmp_path_factory):
    AENTD3 = _aentd3()
    from sb3_aen.common.layout import ObservationLayout

    folder = tmp_path_factory.mktemp("team")
    for i, agent in enumerate(("left", "right")):
        model = AENTD3("MlpPolicy", _ArmView(), observation_layout=ObservationLayout.consecutive(6, [6]),
                       partner_action_space=spaces.Box(-0.04, 0.04, shape=(3,), dtype=np.float32),
                       learning_starts=40, batch_size=32, policy_kwargs=dict(net_arch=[32, 32]), seed=i, device="cpu")
        model.learn(80)
        model.save(folder / f"{agent}.zip")
    return folder


def test_aentd3_parity_with_predict(aen_zips, tmp_path):
    AENTD3 = _aentd3()
    zip_path = aen_zips / "left.zip"
    assert algorithm_of_zip(zip_path) is AENTD3
    out = export_policy(zip_path, tmp_path / "exp", name="left")
    model = AENTD3.load(zip_path, device="cpu")
    obs = _random_obs(model.observation_space, N_PARITY)
    want, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(OnnxPolicy.from_folder(out).predict(obs), want, atol=1e-5, rtol=0)
    (p,) = load_manifest(out).policies
    assert p.layout == {"own": [[0, 6]], "partners": [[6, 12]], "shared": []}
    assert p.source["algorithm"] == "AENTD3"


def test_aentd3_actor_ignores_partner_state_in_the_exported_graph(aen_zips, tmp_path):
    out = export_policy(aen_zips / "left.zip", tmp_path / "exp", name="left")
    policy = OnnxPolicy.from_folder(out)
    obs = _random_obs(_ArmView().observation_space, 64)
    changed = obs.copy()
    changed[:, 6:] = np.random.default_rng(3).uniform(-3, 3, size=(64, 6))
    np.testing.assert_array_equal(policy.predict(obs), policy.predict(changed))


def test_local_actor_exports_and_the_manifest_says_what_it_reads(aen_zips, tmp_path):
    AENTD3 = _aentd3()
    from sb3_aen.common.layout import ObservationLayout

    model = AENTD3("MlpPolicy", _ArmView(), observation_layout=ObservationLayout.consecutive(6, [6]),
                   partner_action_space=spaces.Box(-0.04, 0.04, shape=(3,), dtype=np.float32), actor_view="local",
                   learning_starts=40, batch_size=32, policy_kwargs=dict(net_arch=[32, 32]), seed=0, device="cpu")
    model.learn(80)
    model.save(tmp_path / "local.zip")
    out = export_policy(tmp_path / "local.zip", tmp_path / "exp", name="left")
    obs = _random_obs(model.observation_space, N_PARITY)
    policy = OnnxPolicy.from_folder(out)
    np.testing.assert_allclose(policy.predict(obs), model.predict(obs, deterministic=True)[0], atol=1e-5, rtol=0)
    changed = obs.copy()
    changed[:, 6:] = np.random.default_rng(3).uniform(-3, 3, size=(N_PARITY, 6))
    assert np.abs(policy.predict(obs) - policy.predict(changed)).max() > 1e-4  # it reads the partner's joints
    (p,) = load_manifest(out).policies
    assert p.actor_view == "local"
    assert json.loads((out / "manifest.json").read_text())["policies"][0]["observation"]["actor_view"] == "local"
    own = export_policy(aen_zips / "left.zip", tmp_path / "own", name="left")
    assert load_manifest(own).policies[0].actor_view == "own"


def test_team_export_with_lift_fields_drives_a_command_layout(aen_zips, tmp_path):
    AENTD3 = _aentd3()
    out = export_team({"left": aen_zips / "left.zip", "right": aen_zips / "right.zip"}, tmp_path / "team",
                      fields="two_arm_lift")
    team = TeamPolicy(out)
    assert team.layout.slot_names() == [f"{a}.{j}" for a in ("left", "right") for j in ("shoulder_lift", "elbow", "wrist_1")]
    right = load_manifest(out).policies[1]
    assert [f.name for f in right.observation_fields] == ["right.q", "left.q"]
    rng = np.random.default_rng(5)
    ql, qr = rng.uniform(-2, 2, 6), rng.uniform(-2, 2, 6)
    cmd = team({"left.q": ql, "right.q": qr})
    want_l, _ = AENTD3.load(aen_zips / "left.zip", device="cpu").predict(np.r_[ql, qr].astype(np.float32), deterministic=True)
    want_r, _ = AENTD3.load(aen_zips / "right.zip", device="cpu").predict(np.r_[qr, ql].astype(np.float32), deterministic=True)
    np.testing.assert_allclose(cmd, np.r_[want_l, want_r], atol=1e-5, rtol=0)


def test_centralized_lift_export_commands_both_arms(tmp_path):
    class Central(_ArmView):
        def __init__(self):
            super().__init__()
            self.action_space = spaces.Box(-0.04, 0.04, shape=(6,), dtype=np.float32)

    model = TD3("MlpPolicy", Central(), learning_starts=10, policy_kwargs=dict(net_arch=[16]), device="cpu")
    out = export_policy(model, tmp_path / "c", name="team", observation_fields="two_arm_lift")
    team = TeamPolicy(out)
    assert team.layout.size == 6 and {a for a, _ in team.layout.slots} == {"left", "right"}
    with pytest.raises(ExportError, match="does not look like the two-arm lift"):
        export_policy(TD3("MlpPolicy", "Pendulum-v1", device="cpu"), tmp_path / "p",
                      observation_fields="two_arm_lift")


def _corrupt(folder: Path, edit) -> Path:
    data = json.loads((folder / "manifest.json").read_text())
    edit(data)
    (folder / "manifest.json").write_text(json.dumps(data))
    return folder


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.update(format="other"), "manifest.format"),
        (lambda d: d.update(schema_version=99), "schema_version 99 is not supported"),
        (lambda d: d.update(policy_rate_hz=-4), "policy_rate_hz"),
        (lambda d: d["policies"][0]["action"].update(low=[3.0]), "low < high"),
        (lambda d: d["policies"][0]["action"].update(low=[0.0, 1.0]), "expected 1 numbers"),
        (lambda d: d["policies"][0].update(onnx="../evil.onnx"), "inside the export folder"),
        (lambda d: d["policies"][0]["observation"]["fields"][0].update(size=0), "positive integer"),
        (lambda d: d["policies"][0].pop("action"), "missing key 'action'"),
        # The hash is required: removing it must not switch the check off.
        (lambda d: d["policies"][0].pop("onnx_sha256"), "missing key 'onnx_sha256'"),
        (lambda d: d["policies"][0].update(onnx_sha256=""), "expected 64 hex digits"),
        # Strict types: a bool is not a number, strings are not converted, numbers are finite and positive.
        (lambda d: d.update(policy_rate_hz=True), r"policy_rate_hz: expected a positive finite number, got True"),
        (lambda d: d.update(policy_rate_hz="4"), r"policy_rate_hz: expected a positive finite number, got '4'"),
        (lambda d: d.update(policy_rate_hz=float("inf")), r"policy_rate_hz: expected a positive finite number, got inf"),
        (lambda d: d.update(schema_version=True), "schema_version: expected an integer, got True"),
        (lambda d: d["policies"][0]["action"].update(low=[True]), r"action.low\[0\]: expected a finite number, got True"),
        (lambda d: d["policies"][0]["action"].update(high=["2"]), r"action.high\[0\]: expected a finite number"),
        (lambda d: d["policies"][0]["observation"].update(
            normalization={"mean": [0, 0, 0], "var": [1, 1, 1], "epsilon": True, "clip": 5.0}),
         r"normalization.epsilon: expected a positive finite number, got True"),
        (lambda d: d["policies"][0]["observation"]["fields"][0].update(joints="abc"), r"joints: expected a list"),
        (lambda d: d["policies"][0].update(name=True), r"policies\[0\].name: expected a non-empty string"),
        (lambda d: d["policies"][0]["observation"].update(actor_view="all"), r"actor_view: expected one of"),
        # the pendulum's TD3 has no layout: an actor view would describe nothing
        (lambda d: d["policies"][0]["observation"].update(actor_view="own"), r"actor_view: .* has no layout"),
    ],
)
def test_manifest_validation_names_the_problem(pendulum_zip, tmp_path, edit, message):
    out = _corrupt(export_policy(pendulum_zip, tmp_path / "exp", parity_samples=0), edit)
    with pytest.raises(ManifestError, match=message):
        load_manifest(out)


def test_bool_policy_rate_is_refused_at_export_and_in_code(pendulum_zip, tmp_path):
    from sb3_aen.deploy import Manifest

    with pytest.raises(ExportError, match="policy_rate_hz must be a positive, finite number of Hz, got True"):
        export_policy(pendulum_zip, tmp_path / "exp", policy_rate_hz=True, parity_samples=0)
    assert list(tmp_path.iterdir()) == []
    entry = load_manifest(export_policy(pendulum_zip, tmp_path / "ok", parity_samples=0)).policies[0]
    with pytest.raises(ManifestError, match="policy_rate_hz: expected a positive finite number, got True"):
        Manifest(policies=(entry,), policy_rate_hz=True)


def _graph(path: Path, n_in: int, n_out: int, symbolic: bool = False) -> None:
    """A tiny valid ONNX graph ``action = obs @ W`` with ``n_in`` inputs and ``n_out`` outputs.

    ``symbolic``: reshape the product to ``(batch, -1)`` through a runtime shape, so that the graph's
    declared output width is a symbol (``n``) that onnxruntime cannot resolve before running it.
    """
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    init = [numpy_helper.from_array(np.full((n_in, n_out), 1e-3, dtype=np.float32), "W")]
    nodes = [helper.make_node("MatMul", ["obs", "W"], ["y" if symbolic else "action"])]
    if symbolic:
        init.append(numpy_helper.from_array(np.array([-1], dtype=np.int64), "minus_one"))
        nodes += [helper.make_node("Shape", ["obs"], ["batch_dim"], start=0, end=1),
                  helper.make_node("Concat", ["batch_dim", "minus_one"], ["shape"], axis=0),
                  helper.make_node("Reshape", ["y", "shape"], ["action"])]
    graph = helper.make_graph(
        nodes, "g", [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", n_in])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", "n" if symbolic else n_out])], init)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.save(model, str(path))


def replace_graph(folder: Path, name: str, content: bytes | tuple[int, int] | tuple[int, int, bool]) -> None:
    """Replace policy ``name``'s ONNX file (bytes, or a ``_graph`` shape) and record its new SHA-256.

    Updating the hash models a folder whose manifest and graphs are consistent with each other but not
    with the export (graphs mixed from another export, a manifest regenerated by hand): what the shape
    and load checks exist for, since the hash check alone would not catch it.
    """
    path = folder / f"{name}.onnx"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        _graph(path, *content)
    data = json.loads((folder / "manifest.json").read_text())
    (entry,) = [p for p in data["policies"] if p["name"] == name]
    entry["onnx_sha256"] = sha256_file(path)
    (folder / "manifest.json").write_text(json.dumps(data))


@pytest.fixture(scope="module")
def team_export(aen_zips, tmp_path_factory) -> Path:
    return export_team({"left": aen_zips / "left.zip", "right": aen_zips / "right.zip"},
                       tmp_path_factory.mktemp("team_export") / "exp", fields="two_arm_lift", parity_samples=0)


def _copy(folder: Path, tmp_path: Path) -> Path:
    import shutil

    return Path(shutil.copytree(folder, tmp_path / folder.name))


def test_graph_output_width_must_match_each_members_action_fields(team_export, tmp_path):
    """A 4-output left graph and a 2-output right graph sum to the team's 6 commands: refuse, naming 'left'."""
    out = _copy(team_export, tmp_path)
    replace_graph(out, "left", (12, 4))
    replace_graph(out, "right", (12, 2))
    with pytest.raises(ManifestError, match=r"^policy 'left': left.onnx output 'action' has shape \[batch, 4\], but "
                                            r"the manifest's action fields sum to 3 \(expected \[batch, 3\]\)"):
        TeamPolicy(out)
    replace_graph(out, "left", (12, 3))
    with pytest.raises(ManifestError, match=r"^policy 'right': right.onnx output 'action' has shape \[batch, 2\]"):
        TeamPolicy(out)
    replace_graph(out, "right", (12, 3))
    assert TeamPolicy(out).layout.size == 6  # consistent again: loads


def test_graph_input_width_and_names_must_match_the_manifest(team_export, tmp_path):
    out = _copy(team_export, tmp_path)
    replace_graph(out, "right", (10, 3))
    with pytest.raises(ManifestError, match=r"^policy 'right': right.onnx input 'obs' has shape \[batch, 10\], but "
                                            r"the manifest's observation fields sum to 12"):
        TeamPolicy(out)
    import onnx

    model = onnx.load(str(team_export / "right.onnx"))
    model.graph.output[0].name = "act"
    model.graph.node[-1].output[0] = "act"
    replace_graph(out, "right", model.SerializeToString())
    with pytest.raises(ManifestError, match=r"policy 'right': right.onnx has inputs \['obs'\] and outputs \['act'\]"):
        TeamPolicy(out)


def test_symbolic_output_width_is_checked_by_running_the_graph(team_export, tmp_path):
    """Declared shapes can be symbolic (or wrong): one zero observation shows the real output width."""
    out = _copy(team_export, tmp_path)
    replace_graph(out, "left", (12, 4, True))
    replace_graph(out, "right", (12, 3, True))
    import onnxruntime as ort

    assert ort.InferenceSession(str(out / "left.onnx")).get_outputs()[0].shape == ["batch", "n"]
    with pytest.raises(ManifestError, match=r"^policy 'left': left.onnx output 'action' is float32 of shape \[1, 4\] "
                                            r"for one observation, but the manifest's action fields sum to 3"):
        TeamPolicy(out)
    replace_graph(out, "left", (12, 3, True))
    assert TeamPolicy(out).layout.size == 6


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_truncated_or_garbage_onnx_is_a_one_line_manifest_error(pendulum_zip, tmp_path, damage):
    out = export_policy(pendulum_zip, tmp_path / "exp", parity_samples=0)
    good = (out / "policy.onnx").read_bytes()
    replace_graph(out, "policy", good[: len(good) // 3] if damage == "truncated" else b"\x00garbage" * 50)
    with pytest.raises(ManifestError, match=r"policy.onnx: policy 'policy': not a loadable ONNX graph "
                                            r"\(InvalidProtobuf: .*\); the file is truncated or damaged") as info:
        OnnxPolicy.from_folder(out)
    assert "\n" not in str(info.value)
    # With the hash left as exported, the same damage is caught earlier, by the hash.
    replace_graph(out, "policy", good)
    (out / "policy.onnx").write_bytes(good[:100])
    with pytest.raises(ManifestError, match="SHA-256 does not match"):
        OnnxPolicy(out / "policy.onnx", load_manifest(out, verify=False).policies[0])


def _damaged_zip(src: Path, dst: Path) -> Path:
    """``src`` rewritten with half of its ``policy.pth``: a valid zip whose weights cannot be read."""
    import zipfile

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            zout.writestr(item, data[: len(data) // 2] if item.filename == "policy.pth" else data)
    return dst


def test_damaged_checkpoint_is_a_one_line_export_error(pendulum_zip, tmp_path):
    bad = _damaged_zip(pendulum_zip, tmp_path / "bad.zip")
    with pytest.raises(ExportError, match=r"bad.zip: cannot load this TD3 checkpoint \(RuntimeError: .*\); "
                                          r"the zip or its policy.pth is damaged") as info:
        export_policy(bad, tmp_path / "exp")
    assert "\n" not in str(info.value)
    (tmp_path / "stats.pkl").write_bytes(b"\x80\x04garbage")
    with pytest.raises(ExportError, match=r"stats.pkl: cannot read the VecNormalize statistics"):
        export_policy(pendulum_zip, tmp_path / "exp", vec_normalize=tmp_path / "stats.pkl")
    assert sorted(x.name for x in tmp_path.iterdir()) == ["bad.zip", "stats.pkl"]


def test_one_team_member_alone_is_refused_with_lift_fields(aen_zips, tmp_path):
    """Alone, the agent's partner joints would be exported as a 6-wide 'shared' field and its partner's arm
    would get no command: refuse, and say to export the team."""
    with pytest.raises(ExportError, match=r"policy 'left' is one agent of a team \(its observation holds 1 "
                                          r"partner\(s\)\), but the export holds only \['left'\]: export the whole team"):
        export_policy(aen_zips / "left.zip", tmp_path / "a", name="left", observation_fields="two_arm_lift")
    with pytest.raises(ExportError, match="one agent of a team"):
        export_team({"right": aen_zips / "right.zip"}, tmp_path / "b", fields="auto")
    assert list(tmp_path.iterdir()) == []
    # Generic fields stay allowed (a graph for inspection, which the controller refuses to drive a robot with).
    out = export_policy(aen_zips / "left.zip", tmp_path / "c", name="left", parity_samples=0)
    assert [f.name for f in load_manifest(out).policies[0].observation_fields] == ["obs"]


def test_changed_onnx_file_is_detected(pendulum_zip, tmp_path):
    out = export_policy(pendulum_zip, tmp_path / "exp", parity_samples=0)
    with open(out / "policy.onnx", "ab") as f:
        f.write(b"\0")
    with pytest.raises(ManifestError, match="SHA-256 does not match"):
        load_manifest(out)
    (out / "policy.onnx").unlink()
    with pytest.raises(ManifestError, match="is missing"):
        load_manifest(out)


def test_deploy_imports_without_torch_or_sb3(pendulum_zip, tmp_path):
    """Run the controller side in a fresh interpreter where torch and SB3 cannot even be imported."""
    out = export_policy(pendulum_zip, tmp_path / "exp", parity_samples=0)

    class Central(_ArmView):
        def __init__(self):
            super().__init__()
            self.action_space = spaces.Box(-0.04, 0.04, shape=(6,), dtype=np.float32)

    lift_out = export_policy(TD3("MlpPolicy", Central(), policy_kwargs=dict(net_arch=[16]), device="cpu"),
                             tmp_path / "lift", name="team", observation_fields="two_arm_lift", parity_samples=0)
    script = textwrap.dedent(f"""
        import sys
        class Block:
            BLOCKED = ("torch", "stable_baselines3", "gymnasium", "pettingzoo", "matplotlib", "mujoco", "robosuite",
                       "rtde_control", "rtde_receive")
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in self.BLOCKED:
                    raise ImportError(f"blocked in this test: {{name}}")
                return None
        sys.meta_path.insert(0, Block())
        import numpy as np
        import sb3_aen.deploy as d
        p = d.OnnxPolicy.from_folder({str(out)!r})
        a = p(np.zeros(3, dtype=np.float32))
        assert a.shape == (1,)
        # The whole controller runs too: policy -> interpolator -> safety filter -> backend -> CSV log.
        from sb3_aen.deploy.controller import lift_layout
        lift = d.TeamPolicy({str(lift_out)!r})
        backend = d.KinematicBackend({{"left": [0.0] * 6, "right": [0.0] * 6}}, virtual_time=True)
        loop, log = d.build_controller(lift, backend)
        assert loop.run(max_ticks=20).ticks == 20 and lift.layout == lift_layout()
        log.write_csv({str(tmp_path / "run.csv")!r})
        heavy = [m for m in ("torch", "stable_baselines3", "gymnasium", "matplotlib", "mujoco") if m in sys.modules]
        assert not heavy, heavy
        print("ok")
    """)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip().endswith("ok")


def test_plain_import_of_deploy_leaves_torch_and_sb3_unloaded():
    """With everything installed, ``import sb3_aen.deploy`` alone must not pull in the learners."""
    script = "import sys, sb3_aen.deploy; print(sorted(m for m in ('torch', 'stable_baselines3') if m in sys.modules))"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip() == "[]"
