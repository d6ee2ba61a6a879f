"""Two AENTD3 learners train together on the two-arm lift (real MuJoCo physics, a short run)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

th.set_num_threads(1)

pytest.importorskip("mujoco")
two_arm_lift = pytest.importorskip("sb3_aen.envs.two_arm_lift")
aen_td3 = pytest.importorskip("sb3_aen.aen_td3")

from sb3_aen.multiagent import Coordinator, evaluate_team, make_team  # noqa: E402


@pytest.mark.slow  # ~40 s on one core: scene compilation plus 300 steps with 2 x 200 gradient steps
def test_two_aentd3_train_on_two_arm_lift(tmp_path):
    from stable_baselines3.common.logger import configure

    env = two_arm_lift.parallel_env()
    team = make_team(env, "AENTD3", seed=0, learning_starts=100, batch_size=64, policy_kwargs={"net_arch": [32]})
    left, right = team.models["left"], team.models["right"]
    # the derived views: own 6 joint angles, then the partner's 6; the AEN estimates the partner's 3 velocities
    assert left.observation_space.shape == (12,)
    assert left.partner_action_space.shape == (3,)
    np.testing.assert_allclose(left.partner_action_space.high, 0.04)
    left.set_logger(configure(str(tmp_path / "log"), ["csv"]))

    team.learn(300, log_interval=1)
    assert left.num_timesteps == right.num_timesteps == team.num_timesteps == 300
    assert left.replay_buffer.size() == 300 and left._n_updates > 0 and right._n_updates > 0

    import pandas as pd

    mse = pd.read_csv(tmp_path / "log" / "progress.csv")["aen/mse_vs_true"].dropna()
    assert len(mse) > 0 and np.all(np.isfinite(mse))
    assert np.all(mse <= (2 * 0.04) ** 2)  # both estimate and truth lie within +-0.04 rad/s

    obs, _ = env.reset(seed=1)
    actions = team.predict(obs)
    assert all(np.all(np.abs(a) <= 0.04 + 1e-7) for a in actions.values())

    path = team.save(tmp_path / "team")
    loaded = Coordinator.load(path, env)
    for a in ("left", "right"):
        np.testing.assert_array_equal(loaded.predict(obs)[a], actions[a])
    result = evaluate_team(loaded, two_arm_lift.parallel_env(), n_episodes=1, seed=0)
    assert result.success_rate in (0.0, 1.0)
