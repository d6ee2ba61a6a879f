"""The fast cooperative lift env: PettingZoo API, task logic, speed, and that it imports no learner."""

import subprocess
import sys

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from sb3_aen.envs.cooperative import CooperativeLiftEnv, parallel_env


@pytest.mark.parametrize("n_agents", [2, 3, 5])
def test_parallel_api(n_agents):
    parallel_api_test(parallel_env(n_agents=n_agents), num_cycles=200)


def test_spaces_and_shared_features():
    env = parallel_env(n_agents=3)
    assert env.possible_agents == ["agent_0", "agent_1", "agent_2"]
    obs, _ = env.reset(seed=0)
    for a in env.possible_agents:
        assert env.observation_space(a).shape == (2,)
        assert env.action_space(a).shape == (1,)
        assert env.observation_space(a).contains(obs[a])
    shared = env.shared_observation()
    assert env.shared_observation_space.contains(shared)
    z = np.array([obs[a][0] for a in env.possible_agents])
    np.testing.assert_allclose(shared, [z.mean(), z.max() - z.min()], atol=1e-6)
    assert parallel_env(shared_features=False).shared_observation_space is None
    assert parallel_env(shared_features=False).shared_observation() is None


def test_seed_reproducible():
    def rollout(seed):
        env = parallel_env()
        obs, _ = env.reset(seed=seed)
        out = [obs["agent_0"].copy()]
        for _ in range(5):
            obs, *_ = env.step({a: np.array([0.3]) for a in env.agents})
            out.append(obs["agent_1"].copy())
        return np.array(out)

    np.testing.assert_array_equal(rollout(3), rollout(3))
    assert not np.array_equal(rollout(3), rollout(4))


def test_reward_depends_on_partner_action():
    """Same own action, different partner action -> different shared reward: the task needs coordination."""
    rewards = []
    for partner in (0.5, -0.5):
        env = parallel_env(speeds=[1.0, 1.0])
        env.reset(seed=0)
        _, r, *_ = env.step({"agent_0": np.array([0.5]), "agent_1": np.array([partner])})
        rewards.append(r["agent_0"])
    assert rewards[0] > rewards[1] + 0.1


def test_unequal_speeds_tilt_the_bar_and_terminate():
    env = parallel_env(speeds=[1.0, 0.5], max_tilt=0.25)
    env.reset(seed=0)
    for _ in range(40):
        _, r, term, trunc, info = env.step({a: np.array([1.0]) for a in env.agents})
        if term["agent_0"]:
            break
    assert term["agent_0"] and not trunc["agent_0"]
    assert r["agent_0"] == -1.0
    assert info["agent_0"]["is_success"] is False
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({"agent_0": np.zeros(1), "agent_1": np.zeros(1)})


def test_coordinated_policy_succeeds_and_truncates():
    """A policy that compensates the unequal speeds keeps the bar level and reaches the goal."""
    env = parallel_env(speeds=[1.0, 0.5])
    successes = []
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        while env.agents:
            # both ends move at the slow actuator's pace: agent_0 commands half as much
            up = np.clip(4 * (obs["agent_0"][1] - obs["agent_0"][0]), -1, 1)
            obs, _, term, trunc, info = env.step({"agent_0": np.array([0.5 * up]), "agent_1": np.array([up])})
        assert trunc["agent_0"] and not term["agent_0"]
        successes.append(info["agent_0"]["is_success"])
    assert np.mean(successes) >= 0.9


def test_bad_arguments():
    with pytest.raises(ValueError, match="n_agents"):
        CooperativeLiftEnv(n_agents=1)
    with pytest.raises(ValueError, match="speeds"):
        CooperativeLiftEnv(n_agents=2, speeds=[1.0])
    env = parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="missing actions"):
        env.step({"agent_0": np.zeros(1)})
    with pytest.raises(ValueError, match="non-finite"):
        env.step({"agent_0": np.array([np.nan]), "agent_1": np.zeros(1)})


def test_long_run_with_resets():
    """5000 steps with resets at every episode end (the rate is benchmarks/bench_cooperative_env.py's)."""
    env = parallel_env()
    env.reset(seed=0)
    act = {a: np.zeros(1, dtype=np.float32) for a in env.possible_agents}
    episodes = 0
    for _ in range(5000):
        obs, _, term, trunc, _ = env.step(act)
        assert all(np.isfinite(o).all() for o in obs.values())
        if term["agent_0"] or trunc["agent_0"]:
            episodes += 1
            env.reset()
    assert episodes >= 1


def test_imports_no_learner():
    code = (
        "import sys, sb3_aen.envs.cooperative as m; m.parallel_env().reset(seed=0); "
        "bad = [k for k in ('torch', 'stable_baselines3') if k in sys.modules]; assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
