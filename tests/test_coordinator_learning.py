"""Teams of AENTD3 learners really learn the cooperative lift task, and a three-agent team trains.

Reference points on the evaluation episodes used here (20 episodes, seed 1000): holding still returns
about 3 (2 agents) / 1.3 (3 agents); a policy that ignores the unequal actuator speeds (same command for
every agent) about 6; a hand-written coordinated policy about 20-28. The thresholds sit well above
what any uncoordinated team reaches, and a weaker seed of the same configuration misses them
(seed 2 reaches 14.9 after 2000 steps), so the test can fail.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.noise import NormalActionNoise

from sb3_aen.envs.cooperative import parallel_env
from sb3_aen.multiagent import evaluate_team, make_team

th.set_num_threads(1)

try:
    from sb3_aen.aen_td3 import AENTD3  # noqa: F401

    HAVE_AENTD3 = True
except ImportError:  # pragma: no cover
    HAVE_AENTD3 = False

pytestmark = pytest.mark.skipif(not HAVE_AENTD3, reason="sb3_aen.aen_td3.AENTD3 is not importable yet")

# Small, fast configuration (the benchmark uses the same): short horizon credit assignment (gamma 0.9)
# suits the 40-step task; tau 0.01 speeds up the targets for the small budget.
HYPERPARAMS = dict(
    learning_starts=300,
    batch_size=128,
    learning_rate=1e-3,
    tau=0.01,
    gamma=0.9,
    policy_kwargs={"net_arch": [64, 64]},
)


def team_for(n_agents: int, seed: int):
    return make_team(
        parallel_env(n_agents=n_agents),
        "AENTD3",
        seed=seed,
        action_noise=NormalActionNoise(np.zeros(1), 0.2 * np.ones(1)),
        **HYPERPARAMS,
    )


def test_two_aentd3_learners_learn_cooperative_lift():
    start = time.perf_counter()
    team = team_for(2, seed=0)
    before = evaluate_team(team, parallel_env(), n_episodes=20, seed=1000)
    team.learn(2000)
    after = evaluate_team(team, parallel_env(), n_episodes=20, seed=1000)
    print(f"2 agents: return {before.mean_return:.1f} -> {after.mean_return:.1f}, success {after.success_rate:.2f}, "
          f"{time.perf_counter() - start:.0f}s")
    assert after.mean_return > 15.0, after
    assert after.mean_length == 40.0  # never tips the bar over
    assert after.success_rate >= 0.3


@pytest.mark.slow
def test_three_aentd3_learners_train():
    team = team_for(3, seed=0)
    team.learn(2000)
    after = evaluate_team(team, parallel_env(n_agents=3), n_episodes=20, seed=1000)
    print(f"3 agents: return {after.mean_return:.1f}, length {after.mean_length:.1f}")
    assert after.mean_return > 12.0, after
    assert after.mean_length > 35.0
