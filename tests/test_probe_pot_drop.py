"""benchmarks/probe_pot_drop.py: its scripted probes and contact reading on the real (MuJoCo) lift."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_aen.envs.two_arm_lift import parallel_env
from tests.benchmark_modules import load_benchmark


@pytest.fixture(scope="module")
def probe():
    return load_benchmark("probe_pot_drop")


def test_scripted_probes_and_contacts(probe):
    env = parallel_env()
    env.reset()
    env.step({agent: np.zeros(3) for agent in env.agents})  # contacts are computed by a physics step
    assert probe.gripper_contacts(env) == {0, 1}  # the grasped start: both grippers on their handles
    level = probe.scripted_episode(env)
    assert level["steps"] == 200 and level["final_height"] > 1.3 and not level["safety_stop"]
    tilted = probe.scripted_episode(env, right_lag=0.08)  # one arm 8 cm lower: tilted, still held
    assert tilted["max_tilt"] > 0.2 and tilted["final_height"] > 1.3
    assert probe.gripper_contacts(env) == {0, 1}
    env.close()
