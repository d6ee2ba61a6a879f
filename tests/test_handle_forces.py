"""The force each gripper exerts on its handle (``infos["handle_force"]``), checked against cases worked by hand."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from sb3_aen.envs.two_arm_lift import ScriptedLift, parallel_env
from tests import two_arm_lift_fixtures as fixtures
from tests.two_arm_lift_fixtures import run_episode

mujoco_env = fixtures.mujoco_env
robosuite_env = fixtures.robosuite_env
robosuite_scripted = fixtures.robosuite_scripted
ROOT = Path(__file__).resolve().parents[1]
G = 9.81


def _forces(trace) -> np.ndarray:
    return np.array([[i["handle_force"][a] for a in ("left", "right")] for i in trace.infos])  # (T, 2, 3)


def test_a_lifted_pot_hangs_on_the_two_handle_forces(robosuite_scripted, mujoco_env):
    # Held still in the air, the only other force on the pot is its weight: the grippers' vertical forces on it
    # add up to m g (1.212 kg), and the squeeze of each gripper's two fingers cancels in its net force.
    mass = float(mujoco_env.backend.model.body_mass[mujoco_env.backend.index.pot_body])
    for trace in (robosuite_scripted, run_episode(mujoco_env, ScriptedLift(mujoco_env.model))):
        f = _forces(trace)
        hanging = f[-10:]  # the scripted lift holds still at the top for its last ~30 steps
        np.testing.assert_allclose(hanging[:, :, 2].sum(axis=1), mass * G, rtol=0.1)
        norms = np.linalg.norm(f, axis=2)
        np.testing.assert_allclose(norms, np.array([[i["handle_force_norm"][a] for a in ("left", "right")]
                                                     for i in trace.infos]), rtol=1e-9)
        assert np.allclose([i["handle_force_max"] for i in trace.infos], norms.max(axis=1))


def test_squeezing_the_pot_reads_more_force_than_holding_still():
    env = parallel_env(delta=1.0)  # no safety stop: the probe squeezes on purpose

    def peak(action) -> tuple[float, float]:
        env.reset()
        forces, devs = [], []
        for _ in range(6):
            _, _, _, _, infos = env.step({a: np.asarray(action, dtype=float) for a in ("left", "right")})
            forces.append(infos["left"]["handle_force_max"])
            devs.append(infos["left"]["gripper_dist_dev"])
        return max(forces), max(devs)

    hold, hold_dev = peak([0.0, 0.0, 0.0])
    squeeze, squeeze_dev = peak([0.0, 0.03, -0.03])  # elbow in, wrist back: both grippers move toward the pot
    assert squeeze_dev > hold_dev + 0.005  # the probe does squeeze (measured 9.3 mm in 6 steps)
    assert squeeze > hold + 10.0, (hold, squeeze)  # measured: 42.5 N against 16.6 N


def test_backends_agree_on_the_handle_force(robosuite_scripted, mujoco_env):
    replay = run_episode(mujoco_env, actions=robosuite_scripted.actions)
    a = np.array([i["handle_force_max"] for i in robosuite_scripted.infos])
    b = np.array([i["handle_force_max"] for i in replay.infos])
    # measured on the scripted lift: max difference 0.84 N, median 0.11 N, peaks 7.4 / 7.3 N
    assert np.abs(a - b).max() < 2.0 and abs(a.max() - b.max()) < 1.0


def test_evaluate_reports_peak_and_mean_handle_force(tmp_path):
    from sb3_aen.workflows.evaluation import evaluate_run, format_table

    run = tmp_path / "td3"
    shutil.copytree(ROOT / "checkpoints" / "td3", run)
    result = evaluate_run(run, env_overrides={"horizon": 5}, out="")
    record = result["episode_records"][0]
    assert 0 < record["mean_handle_force"] <= record["peak_handle_force"] == result["peak_handle_force"]
    assert "peak handle force (N)" in format_table([result])
