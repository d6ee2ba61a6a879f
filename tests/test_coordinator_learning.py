"""Teams of AENTD3 learners really learn the cooperative lift task, and a three-agent team trains.

Reference points on the evaluation episodes used here (20 episodes, seed 1000): holding still returns
about 3 (2 agents) / 1.3 (3 agents); a policy that ignores the unequal actuator speeds (same command for
every agent) about 6; a hand-written coordinated policy about 20-28. Floating-point results differ between
CPUs, so the two-agent test judges the median of three seeds, not one seed's value: measured here after
2000 steps, seeds 0-5 return 25.1 / 17.6 / 15.2 / 25.2 / 17.3 / 11.7 with mean lengths 37.6-40. The
threshold sits at twice the uncoordinated team's return, below every measured seed's median.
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
    before, after = [], []
    for seed in (0, 1, 2):
        team = team_for(2, seed=seed)
        before.append(evaluate_team(team, parallel_env(), n_episodes=20, seed=1000))
        team.learn(2000)
        after.append(evaluate_team(team, parallel_env(), n_episodes=20, seed=1000))
    returns = [r.mean_return for r in after]
    print(f"2 agents: return {[round(r.mean_return, 1) for r in before]} -> {[round(r, 1) for r in returns]}, "
          f"{time.perf_counter() - start:.0f}s")
    assert np.median(returns) > 12.0, after  # uncoordinated: ~6
    assert np.median(returns) > np.median([r.mean_return for r in before]) + 8.0
    assert all(r.mean_length > 35.0 for r in after), after  # the bar is rarely tipped over


@pytest.mark.slow
def test_three_aentd3_learners_train():
    team = team_for(3, seed=0)
    team.learn(2000)
    after = evaluate_team(team, parallel_env(n_agents=3), n_episodes=20, seed=1000)
    print(f"3 agents: return {after.mean_return:.1f}, length {after.mean_length:.1f}")
    assert after.mean_return > 12.0, after
    assert after.mean_length > 35.0
