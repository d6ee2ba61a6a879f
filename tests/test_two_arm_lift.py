"""The two-arm lift env: API contracts, task definition, scripted lift, backend parity, bad input.

Real robosuite and MuJoCo physics throughout. One robosuite episode per session (see
``tests/two_arm_lift_fixtures.py``); the rest runs on the native backend.
"""

from __future__ import annotations

import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from sb3_aen.envs.two_arm_lift import AGENTS, CentralizedTwoArmLift, ScriptedLift, parallel_env
from sb3_aen.envs.two_arm_lift.task import TwoArmLiftConfig, evaluate_step, tilt_from_quat
from tests import two_arm_lift_fixtures as fixtures
from tests.two_arm_lift_fixtures import run_episode

# session fixtures shared by the two-arm lift test modules (pytest finds them as module attributes)
mujoco_env = fixtures.mujoco_env
robosuite_env = fixtures.robosuite_env
robosuite_scripted = fixtures.robosuite_scripted

PAPER_GRASP_Q = np.array([-0.337, -1.430, 2.397, -2.538, -1.571, -0.337])
INFO_KEYS = {"pot_height", "tilt", "tilt_deg", "gripper_dist_dev", "r_height", "r_angle", "r_gap", "safety_stop",
             "action_clipped"}


def zeros():
    return {a: np.zeros(3, dtype=np.float32) for a in AGENTS}


# -- API ---------------------------------------------------------------------------------------------


def test_parallel_api_mujoco(mujoco_env):
    parallel_api_test(mujoco_env, num_cycles=300)


def test_spaces_and_contract(mujoco_env):
    env = mujoco_env
    assert env.possible_agents == ["left", "right"]
    for agent in AGENTS:
        obs_space, act_space = env.observation_space(agent), env.action_space(agent)
        assert obs_space.shape == (6,) and obs_space.dtype == np.float32
        assert act_space.shape == (3,)
        np.testing.assert_allclose(act_space.low, -0.04)
        np.testing.assert_allclose(act_space.high, 0.04)
    assert env.metadata["render_fps"] == 4
    assert env.shared_observation_space is None
    with pytest.raises(ValueError, match="shared_features=True"):
        env.shared_observation()
    obs, infos = env.reset()
    assert set(obs) == set(AGENTS) and set(infos) == set(AGENTS)
    for agent in AGENTS:
        assert obs[agent].shape == (6,) and obs[agent].dtype == np.float32
        assert env.observation_space(agent).contains(obs[agent])
        np.testing.assert_allclose(obs[agent], PAPER_GRASP_Q, atol=2e-3)  # the grasped start
    _, rewards, terms, truncs, infos = env.step(zeros())
    assert rewards["left"] == rewards["right"]
    for agent in AGENTS:
        assert INFO_KEYS <= set(infos[agent])
        assert "is_success" not in infos[agent]
        assert terms[agent] is False and truncs[agent] is False


def test_grasped_start(robosuite_env):
    """The IK pose matches the measured one and robosuite itself reports both handles grasped."""
    env = robosuite_env
    np.testing.assert_allclose(env.backend.grasp_q, np.stack([PAPER_GRASP_Q] * 2), atol=1e-3)
    env.reset()
    rs = env.backend.env
    for robot, handle in zip(rs.robots, (rs.pot.handle0_geoms, rs.pot.handle1_geoms)):
        assert rs._check_grasp(gripper=robot.gripper["right"], object_geoms=handle)
    assert env.d0 == pytest.approx(0.310, abs=2e-3)


def test_shared_features():
    env = parallel_env(shared_features=True)
    space = env.shared_observation_space
    assert space is not None and space.shape == (2,)
    obs, infos = env.reset()
    assert obs["left"].shape == (6,)  # agent observations stay the joint angles
    feats = env.shared_observation()
    assert space.contains(feats)
    assert feats[0] == pytest.approx(infos["left"]["pot_height"], abs=1e-6)
    assert feats[1] == pytest.approx(infos["left"]["tilt"], abs=1e-6)
    # lift only the left arm: the pot tilts and the feature (rad) follows the info
    left_up = {"left": np.array([-0.02, -0.02, 0.04], dtype=np.float32), "right": np.zeros(3, np.float32)}
    for _ in range(6):
        _, _, _, _, infos = env.step(left_up)
    feats = env.shared_observation()
    assert infos["left"]["tilt"] > 1e-3
    assert feats[1] == pytest.approx(infos["left"]["tilt"], abs=1e-6)
    assert infos["left"]["r_angle"] == pytest.approx(-infos["left"]["tilt"])
    assert infos["left"]["tilt_deg"] == pytest.approx(math.degrees(infos["left"]["tilt"]))


def test_the_gap_term_is_paid_by_the_real_env():
    """gap_weight > 0: each step's team reward is r_height + r_angle + r_gap, r_gap = -w |d_t - d_0| / delta."""
    env = parallel_env(gap_weight=0.5)
    env.reset()
    left_up = {"left": np.array([-0.02, -0.02, 0.04], dtype=np.float32), "right": np.zeros(3, np.float32)}
    for _ in range(4):
        _, rewards, _, _, infos = env.step(left_up)
        info = infos["left"]
        assert info["r_gap"] == pytest.approx(-0.5 * min(info["gripper_dist_dev"] / 0.02, 1.0))
        assert rewards["left"] == pytest.approx(info["r_height"] + info["r_angle"] + info["r_gap"])
    assert info["r_gap"] < -1e-4  # one arm lifting alone moves its gripper away from the other's


def test_reset_restores_exactly_without_building(monkeypatch):
    env = parallel_env()
    actions = [
        {a: np.random.default_rng(k).uniform(-0.04, 0.04, 3).astype(np.float32) for a in AGENTS} for k in range(8)
    ]
    first = run_episode(env, actions=actions)
    # a reset restores the cached grasped state: it never compiles a model (what made it slow once);
    # its time is benchmarks/bench_env.py's "reset (ms)" column
    import mujoco

    def built(*_args, **_kwargs):
        raise AssertionError("reset compiled a model")

    monkeypatch.setattr(mujoco.MjModel, "from_xml_string", built)
    monkeypatch.setattr(mujoco.MjModel, "from_xml_path", built)
    env.reset()
    second = run_episode(env, actions=actions)
    monkeypatch.undo()
    np.testing.assert_array_equal(np.array(first.joint_angles), np.array(second.joint_angles))
    np.testing.assert_array_equal(first.pot_height, second.pot_height)
    # a second env in the same process starts from the same cached state
    third = run_episode(parallel_env(), actions=actions)
    np.testing.assert_array_equal(np.array(first.joint_angles), np.array(third.joint_angles))


# -- task definition ---------------------------------------------------------------------------------


def test_task_definition_units():
    cfg = TwoArmLiftConfig(horizon=10, delta=0.02, success_height=1.3)
    out = evaluate_step(cfg, pot_height=0.9, tilt=0.1, gripper_dist_dev=0.001, step=3)
    assert out.reward == pytest.approx(0.9 - 0.1)
    assert (out.terminated, out.truncated, out.is_success) == (False, False, None)
    out = evaluate_step(cfg, pot_height=1.4, tilt=0.0, gripper_dist_dev=0.021, step=10)
    assert out.safety_stop and out.terminated and not out.truncated and out.is_success is False
    assert evaluate_step(cfg, pot_height=1.31, tilt=0.0, gripper_dist_dev=0.0, step=10).is_success is True
    assert evaluate_step(cfg, pot_height=1.29, tilt=0.0, gripper_dist_dev=0.0, step=10).is_success is False
    weighted = TwoArmLiftConfig(height_weight=2.0, height_offset=0.87, angle_weight=0.5, termination_penalty=3.0)
    out = evaluate_step(weighted, pot_height=1.0, tilt=0.2, gripper_dist_dev=0.05, step=1)
    assert out.r_height == pytest.approx(0.26) and out.r_angle == pytest.approx(-0.1)
    assert out.reward == pytest.approx(0.26 - 0.1 - 3.0) and out.r_gap == 0.0  # the paper's reward: no gap term
    # the gap term: the used margin |d_t - d_0| / delta, capped at the limit (the trip pays termination_penalty)
    gapped = TwoArmLiftConfig(delta=0.02, gap_weight=0.5)
    out = evaluate_step(gapped, pot_height=1.0, tilt=0.0, gripper_dist_dev=0.01, step=1)
    assert out.r_gap == pytest.approx(-0.25) and out.reward == pytest.approx(1.0 - 0.25)
    assert evaluate_step(gapped, pot_height=1.0, tilt=0.0, gripper_dist_dev=0.05, step=1).r_gap == pytest.approx(-0.5)
    with pytest.raises(ValueError, match="gap_weight must be >= 0"):
        TwoArmLiftConfig(gap_weight=-1.0)
    with pytest.raises(ValueError, match="gap_weight must be a number"):
        TwoArmLiftConfig(gap_weight="0.5")
    # tilt of a rotation by 0.3 rad about x
    assert tilt_from_quat(np.array([math.cos(0.15), math.sin(0.15), 0.0, 0.0])) == pytest.approx(0.3)


def test_holding_still_beats_any_early_termination():
    """The termination trap: ending the episode early must never pay more than staying alive."""
    env = parallel_env()
    hold = run_episode(env, lambda obs: zeros())
    assert hold.truncated and not hold.terminated and len(hold.rewards) == 200
    assert hold.infos[-1]["is_success"] is False  # holding still does not lift the pot
    rng = np.random.default_rng(0)
    trip_policies = {
        "pull apart": lambda obs: {a: np.array([-0.04, 0.04, 0.0], np.float32) for a in AGENTS},
        "squeeze": lambda obs: {a: np.array([0.04, -0.04, 0.0], np.float32) for a in AGENTS},
        "one arm down": lambda obs: {"left": np.array([0.04, 0.04, 0.0], np.float32), "right": np.zeros(3, np.float32)},
        "uniform random": lambda obs: {a: rng.uniform(-0.04, 0.04, 3).astype(np.float32) for a in AGENTS},
    }
    for name, policy in trip_policies.items():
        cut = run_episode(env, policy)
        assert cut.terminated and cut.infos[-1]["safety_stop"], name
        assert cut.infos[-1]["is_success"] is False
        assert len(cut.rewards) < 200
        assert cut.ret < hold.ret, f"{name}: early termination returned {cut.ret:.2f} >= holding still {hold.ret:.2f}"
    # the bound behind it: a cut episode of k steps returns at most k * (max height); holding still ~0.87/step
    assert hold.ret > 170


def test_delta_is_live_and_validated():
    env = parallel_env()
    assert env.delta == 0.02
    env.delta = 0.015
    assert env.delta == env.unwrapped.delta == 0.015
    env.set_delta(0.01)
    assert env.config.delta == 0.01
    for bad in (0, -0.01, float("nan"), float("inf"), "abc", None):
        with pytest.raises(ValueError, match="delta"):
            env.set_delta(bad)
        with pytest.raises(ValueError, match="delta"):
            env.delta = bad
    assert env.delta == 0.01
    with pytest.raises(ValueError, match="delta"):
        parallel_env(delta=0)
    # a tight limit ends the same scripted lift early (and the change applies mid-episode)
    obs, _ = env.reset()
    env.delta = 1e-4
    ctl = ScriptedLift(env.model)
    infos = {}
    for _ in range(200):
        obs, _, terms, _, infos = env.step(ctl(obs))
        if terms["left"]:
            break
    assert infos["left"]["safety_stop"] and infos["left"]["is_success"] is False and not env.agents


# -- scripted lift and parity ------------------------------------------------------------------------


def _check_successful_lift(trace):
    assert len(trace.rewards) == 200 and trace.truncated and not trace.terminated
    assert trace.infos[-1]["is_success"] is True
    assert trace.pot_height[-1] > 1.3
    assert max(i["gripper_dist_dev"] for i in trace.infos) < 0.02
    assert not any(i["safety_stop"] for i in trace.infos)
    assert all("is_success" not in i for i in trace.infos[:-1])
    peak = np.max(np.abs([np.concatenate([a["left"], a["right"]]) for a in trace.actions]))
    assert peak <= 0.04
    assert max(i["tilt"] for i in trace.infos) < math.radians(1)


def test_scripted_lift_mujoco(mujoco_env):
    _check_successful_lift(run_episode(mujoco_env, ScriptedLift(mujoco_env.model)))


def test_scripted_lift_robosuite_and_parity(robosuite_scripted, mujoco_env):
    """The scripted lift succeeds on robosuite; the same action sequence on the native backend agrees
    with it within 1 mm (pot height) and 1 mrad (joint angles) at every step.

    One test, so that the (slow) robosuite episode runs once even when pytest-xdist spreads tests."""
    _check_successful_lift(robosuite_scripted)
    # the native backend drops arm-link contacts: robosuite confirms there are none in the lift
    assert robosuite_scripted.arm_contacts == 0
    native = run_episode(mujoco_env, actions=robosuite_scripted.actions)
    assert len(native.rewards) == len(robosuite_scripted.rewards) == 200
    dh = np.abs(np.array(native.pot_height) - np.array(robosuite_scripted.pot_height))
    dq = np.abs(np.array(native.joint_angles) - np.array(robosuite_scripted.joint_angles))
    assert dh.max() < 1e-3, f"pot height differs by {dh.max() * 1e3:.3f} mm at step {dh.argmax()}"
    assert dq.max() < 1e-3, f"joint angles differ by {dq.max() * 1e3:.3f} mrad"
    assert native.infos[-1]["is_success"] is True


# -- bad input ---------------------------------------------------------------------------------------


def test_bad_actions_raise(mujoco_env):
    env = mujoco_env
    env.reset()
    ok = np.zeros(3, np.float32)
    cases = {
        "missing actions": {"left": ok},
        "unknown agents": {"left": ok, "right": ok, "middle": ok},
        "shape": {"left": np.zeros(6), "right": ok},
        "NaN": {"left": np.array([0.0, np.nan, 0.0]), "right": ok},
        "inf": {"left": ok, "right": np.array([np.inf, 0.0, 0.0])},
        "not numeric": {"left": ["a", "b", "c"], "right": ok},
        "dict": [ok, ok],
    }
    for match, actions in cases.items():
        with pytest.raises(ValueError, match=match):
            env.step(actions)
    env.step(zeros())  # the env is still usable: nothing was applied


def test_out_of_bounds_actions_are_clipped_and_flagged():
    env_a, env_b = parallel_env(), parallel_env()
    env_a.reset()
    env_b.reset()
    big = {"left": np.array([0.5, -0.2, 0.03]), "right": np.zeros(3)}
    clipped = {"left": np.array([0.04, -0.04, 0.03]), "right": np.zeros(3)}
    obs_a, _, _, _, info_a = env_a.step(big)
    obs_b, _, _, _, info_b = env_b.step(clipped)
    assert info_a["left"]["action_clipped"] is True and info_a["right"]["action_clipped"] is False
    assert info_b["left"]["action_clipped"] is False
    np.testing.assert_array_equal(obs_a["left"], obs_b["left"])


def test_step_after_end_raises():
    env = parallel_env(horizon=2)
    env.reset()
    env.step(zeros())
    _, _, _, truncs, infos = env.step(zeros())
    assert truncs["left"] and "is_success" in infos["left"] and env.agents == []
    with pytest.raises(ValueError, match="reset"):
        env.step(zeros())
    env.reset()
    env.step(zeros())


def test_bad_construction_arguments():
    with pytest.raises(ValueError, match="unknown backend"):
        parallel_env(backend="bullet")
    with pytest.raises(ValueError, match="unknown arguments"):
        parallel_env(horizn=100)
    with pytest.raises(ValueError, match="control_freq"):
        parallel_env(control_freq=3)
    with pytest.raises(ValueError, match="render_mode"):
        parallel_env(render_mode="human")
    with pytest.raises(ValueError, match="unknown agent"):
        parallel_env().observation_space("middle")


# -- gymnasium view ----------------------------------------------------------------------------------


def test_gymnasium_registration_and_checker():
    from gymnasium.utils.env_checker import check_env

    import sb3_aen.envs  # noqa: F401  (registers the id)

    env = gym.make("sb3_aen/TwoArmLift-v0")
    assert env.observation_space.shape == (12,) and env.action_space.shape == (6,)
    np.testing.assert_allclose(env.action_space.high, 0.04)
    check_env(env.unwrapped)
    env.unwrapped.delta = 0.015
    assert env.unwrapped.delta == 0.015 and env.unwrapped.parallel.delta == 0.015
    obs, info = env.reset(seed=0)
    obs, reward, terminated, _, info = env.step(np.zeros(6, np.float32))
    assert obs.shape == (12,) and isinstance(reward, float) and not terminated
    assert INFO_KEYS <= set(info)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))


def test_centralized_view_matches_parallel_env():
    """The 12/14-dim joint view is exactly the two agents' observations (+ shared features)."""
    central = CentralizedTwoArmLift(shared_features=True)
    par = parallel_env(shared_features=True)
    assert central.observation_space.shape == (14,)
    obs, _ = central.reset()
    par_obs, _ = par.reset()
    ctl = ScriptedLift(par.model)
    for _ in range(10):
        act = ctl(par_obs)
        obs, r, term, trunc, info = central.step(np.concatenate([act["left"], act["right"]]))
        par_obs, par_r, _, _, par_info = par.step(act)
        np.testing.assert_array_equal(obs[:12], np.concatenate([par_obs["left"], par_obs["right"]]))
        np.testing.assert_array_equal(obs[12:], par.shared_observation())
        assert r == par_r["left"] and info["pot_height"] == par_info["left"]["pot_height"]
        assert not (term or trunc)


# -- rendering ---------------------------------------------------------------------------------------


def test_render_frames_and_video(tmp_path):
    import imageio.v2 as imageio

    from sb3_aen.envs.two_arm_lift import record_episode, write_video

    env = parallel_env(render_mode="rgb_array", render_width=96, render_height=80, horizon=3)
    env.reset()
    try:
        frame = env.render()
    except RuntimeError as exc:  # no OSMesa on this machine (the Makefile installs libosmesa6)
        pytest.skip(f"offscreen rendering unavailable: {exc}")
    assert frame.shape == (80, 96, 3) and frame.dtype == np.uint8 and frame.std() > 5
    info = record_episode(env, lambda obs: zeros(), tmp_path / "lift.gif")
    assert info["frames"] == 4 and (tmp_path / "lift.gif").stat().st_size > 0
    assert len(imageio.mimread(tmp_path / "lift.gif")) == 4
    mp4 = write_video([frame] * 3, tmp_path / "lift.mp4", fps=4)
    assert mp4.stat().st_size > 0
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        write_video([frame], tmp_path / "lift.avi")
    assert not list(tmp_path.glob(".*tmp*"))  # nothing half-written left behind
    with pytest.warns(UserWarning, match="render_mode=None"):
        assert parallel_env().render() is None


# -- dependencies ------------------------------------------------------------------------------------


def test_envs_import_no_learner_and_no_robosuite():
    code = (
        "import sys, sb3_aen.envs, sb3_aen.envs.two_arm_lift, gymnasium; "
        "assert 'sb3_aen/TwoArmLift-v0' in gymnasium.registry; "
        "bad = [m for m in ('torch', 'stable_baselines3', 'robosuite') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.slow
def test_parallel_api_robosuite(robosuite_env):
    parallel_api_test(robosuite_env, num_cycles=100)


@pytest.mark.slow
def test_pruned_model_matches_full_model(mujoco_env):
    """The contact/geom pruning of the native model changes nothing measurable over the scripted lift."""
    from sb3_aen.envs.two_arm_lift.mujoco_backend import MujocoBackend

    reference = run_episode(mujoco_env, ScriptedLift(mujoco_env.model))
    full = parallel_env()
    full.backend = MujocoBackend(prune=False)
    unpruned = run_episode(full, actions=reference.actions)
    np.testing.assert_allclose(unpruned.pot_height, reference.pot_height, atol=1e-4)
    np.testing.assert_allclose(np.array(unpruned.joint_angles), np.array(reference.joint_angles), atol=1e-4)


def test_scripted_warmup_policy_matches_the_lift_and_takes_its_reference_from_start(mujoco_env):
    from sb3_aen.envs.two_arm_lift.scripted import scripted_warmup_policy

    env = mujoco_env
    start, _ = env.reset()
    lift = ScriptedLift(env.model)
    first = lift(start)
    obs, *_ = env.step(first)
    obs, *_ = env.step(lift(obs))  # two steps in: the pose a resumed warm-up may start from
    expected = lift(obs)
    for agent in AGENTS:
        primed = scripted_warmup_policy(env.model, agent, start=start)
        view = np.concatenate([obs[agent], np.zeros(9)])[None]  # own 6 first, then anything
        np.testing.assert_allclose(primed(view)[0], expected[agent], atol=1e-9)
        lazy = scripted_warmup_policy(env.model, agent)  # without start, the first call sets the reference
        np.testing.assert_allclose(lazy(np.concatenate([start[agent], np.zeros(9)])[None])[0], first[agent], atol=1e-9)
    central = scripted_warmup_policy(env.model, None, start=start)
    joint = np.concatenate([obs["left"], obs["right"], np.zeros(3)])[None]
    np.testing.assert_allclose(central(joint)[0], np.concatenate([expected["left"], expected["right"]]), atol=1e-9)
    with pytest.raises(ValueError, match="agent must be one of"):
        scripted_warmup_policy(env.model, "middle")
