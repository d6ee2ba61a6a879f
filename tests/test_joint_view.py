"""The joint view (sb3_aen.common.joint_view): one convention for joining the agents' parts, and its three users."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

from sb3_aen.common.joint_view import JointView, concat_boxes, join_observation
from sb3_aen.envs.cooperative import parallel_env
from sb3_aen.multiagent import CentralizedEnv, make_view_specs


def _small() -> JointView:
    box = lambda n, lo: spaces.Box(lo, lo + 1.0, shape=(n,), dtype=np.float32)  # noqa: E731
    return JointView(
        ("a", "b"),
        {"a": box(2, -1.0), "b": box(1, -2.0)},
        {"a": box(1, -0.5), "b": box(2, -0.25)},
        spaces.Box(0.0, 5.0, shape=(1,), dtype=np.float64),
    )


def test_order_dtype_and_spaces():
    view = _small()
    x = view.join_observation({"b": [7.0], "a": np.array([1.0, 2.0])}, shared=np.array([9.0]))
    np.testing.assert_array_equal(x, [1.0, 2.0, 7.0, 9.0])  # agents in order, then the shared features
    assert x.dtype == np.float32
    obs_space, act_space = view.joint_observation_space(), view.joint_action_space()
    assert obs_space.dtype == act_space.dtype == np.float32
    np.testing.assert_array_equal(obs_space.low, [-1, -1, -2, 0])
    np.testing.assert_array_equal(act_space.high, [0.5, 0.75, 0.75])
    assert (view.observation_dim, view.action_dim) == (4, 3)
    assert view.action_slices() == {"a": slice(0, 1), "b": slice(1, 3)}


def test_round_trip_one_step_and_batches():
    view = _small()
    rng = np.random.default_rng(0)
    for shape in [(), (5,)]:
        obs = {a: rng.normal(size=(*shape, s.shape[0])).astype(np.float32) for a, s in view.observation_spaces.items()}
        shared = rng.normal(size=(*shape, 1)).astype(np.float32)
        parts, shared_back = view.split_observation(view.join_observation(obs, shared))
        assert list(parts) == ["a", "b"]
        for a in obs:
            np.testing.assert_array_equal(parts[a], obs[a])
        np.testing.assert_array_equal(shared_back, shared)
        acts = {a: rng.uniform(-1, 1, size=(*shape, s.shape[0])).astype(np.float32) for a, s in view.action_spaces.items()}
        split = view.split_action(view.join_actions(acts))
        for a in acts:
            np.testing.assert_array_equal(split[a], acts[a])
            assert split[a].dtype == np.float32
    wide = view.split_action(np.array([0.1, 0.2, 0.3]), dtype=np.float64)  # the lift's physics takes float64
    assert wide["b"].dtype == np.float64 and wide["b"].tolist() == [0.2, 0.3]


def test_seen_by_puts_the_agent_first():
    view = JointView.from_parallel_env(parallel_env(n_agents=3))
    assert view.seen_by("agent_1").agents == ("agent_1", "agent_0", "agent_2")
    assert view.seen_by("agent_1").shared_space is view.shared_space
    with pytest.raises(ValueError, match="unknown agent"):
        view.seen_by("ghost")


def test_errors():
    view = _small()
    with pytest.raises(ValueError, match="shared features"):
        view.join_observation({"a": [0, 0], "b": [0]})
    with pytest.raises(ValueError, match=r"expected \(\.\.\., 4\)"):
        view.split_observation(np.zeros(3))
    with pytest.raises(ValueError, match=r"expected \(\.\.\., 3\)"):
        view.split_action(np.zeros(4))
    with pytest.raises(ValueError, match=r"no action for agents \['b'\]"):
        view.join_actions({"a": [0.0]})

    class NoAgents:
        possible_agents: list = []

    with pytest.raises(TypeError, match="PettingZoo ParallelEnv"):
        JointView.from_parallel_env(NoAgents())

    class DiscreteActions:
        possible_agents = ["a"]

        def observation_space(self, agent):
            return spaces.Box(-1, 1, (2,))

        def action_space(self, agent):
            return spaces.Discrete(3)

    with pytest.raises(TypeError, match=r"action space of agent 'a'.*Box"):
        JointView.from_parallel_env(DiscreteActions())


def test_the_team_views_and_the_centralized_env_use_it():
    env = parallel_env(n_agents=3)
    obs, _ = env.reset(seed=4)
    shared = env.shared_observation()
    joint = JointView.from_parallel_env(env)

    central = CentralizedEnv(parallel_env(n_agents=3))
    assert central.observation_space == joint.joint_observation_space()
    assert central.action_space == joint.joint_action_space()
    x, _ = central.reset(seed=4)
    np.testing.assert_array_equal(x, joint.join_observation(obs, shared))

    for agent, spec in make_view_specs(env).items():
        mine = joint.seen_by(agent)
        assert spec.partners == mine.agents[1:]
        assert spec.observation_space == mine.joint_observation_space()
        assert spec.partner_action_space == concat_boxes([joint.action_spaces[p] for p in spec.partners])
        np.testing.assert_array_equal(spec.observation(obs, shared), mine.join_observation(obs, shared))
        np.testing.assert_array_equal(spec.observation(obs, shared), join_observation(obs, mine.agents, shared))


def test_the_zoo_structure_is_a_joint_view():
    pytest.importorskip("rl_zoo3")
    from sb3_aen.zoo import TeamStructure

    env = parallel_env(n_agents=2)
    structure = TeamStructure.from_parallel_env(env)
    assert isinstance(structure, JointView) and isinstance(structure, TeamStructure)
    assert structure.joint_observation_space() == CentralizedEnv(env).observation_space
    again = TeamStructure.from_dict(structure.to_dict())
    assert again.same_as(structure) and again == structure


def test_the_lift_centralized_env_uses_it():
    pytest.importorskip("mujoco")
    import gymnasium as gym

    env = gym.make("sb3_aen/TwoArmLift-v0", physics="fast", shared_features=True).unwrapped
    joint = JointView.from_parallel_env(env.parallel)
    assert joint.agents == ("left", "right")
    assert env.observation_space == joint.joint_observation_space() and env.observation_space.shape == (14,)
    assert env.action_space == joint.joint_action_space()
    x, _ = env.reset(seed=0)
    sent = {}
    step = env.parallel.step

    def spy(actions):
        sent.update(actions)
        return step(actions)

    env.parallel.step = spy
    y, *_ = env.step(np.array([0.01, 0.0, -0.01, 0.02, 0.0, 0.0], dtype=np.float32))
    assert x.dtype == y.dtype == np.float32 and y.shape == (14,)
    assert sent["left"].dtype == np.float64  # the commands reach the physics as float64, as before
    np.testing.assert_array_equal(sent["right"], np.float32([0.02, 0.0, 0.0]).astype(np.float64))
    env.close()
