"""Shared, session-scoped fixtures for the two-arm lift tests.

robosuite is slow (~8-15 control steps/s, seconds to build), so one robosuite env and one scripted
robosuite episode serve all tests; the native backend is cheap to rebuild once the scene is cached.
Import the fixtures into a test module with ``from tests.two_arm_lift_fixtures import *``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".numba_cache"))

import numpy as np
import pytest

from sb3_aen.envs.two_arm_lift import ScriptedLift, parallel_env

__all__ = [
    "Trace",
    "mujoco_env",
    "robosuite_env",
    "robosuite_scripted",
    "run_episode",
]


@dataclass
class Trace:
    """What one episode did, step by step (float64 state read from the backend)."""

    actions: list = field(default_factory=list)
    pot_height: list = field(default_factory=list)
    joint_angles: list = field(default_factory=list)  # (2, 6) per step
    infos: list = field(default_factory=list)  # infos["left"] per step
    rewards: list = field(default_factory=list)
    arm_contacts: int = 0  # contacts touching an arm link (not a gripper), summed over steps
    terminated: bool = False
    truncated: bool = False

    @property
    def ret(self) -> float:
        return float(np.sum(self.rewards))


def _arm_link_contacts(env) -> int:
    model, data = env.backend.model, env.backend.data
    count = 0
    for c in data.contact[: data.ncon]:
        for g in c.geom:
            if model.body(model.geom_bodyid[g]).name.startswith(("robot0_", "robot1_")):
                count += 1
                break
    return count


def run_episode(env, policy=None, actions=None, max_steps=None) -> Trace:
    """Reset and run until the episode ends: ``policy(obs)`` or a fixed ``actions`` list (replayed)."""
    obs, _ = env.reset()
    if policy is not None and hasattr(policy, "reset"):
        policy.reset()
    trace = Trace()
    step = 0
    while env.agents and (max_steps is None or step < max_steps):
        if actions is not None:
            if step >= len(actions):
                break
            act = actions[step]
        else:
            act = policy(obs)
        obs, rewards, terms, truncs, infos = env.step(act)
        trace.actions.append({k: np.array(v) for k, v in act.items()})
        trace.pot_height.append(infos["left"]["pot_height"])
        trace.joint_angles.append(env.backend.index.arm_angles(env.backend.data))
        trace.infos.append(infos["left"])
        trace.rewards.append(rewards["left"])
        trace.arm_contacts += _arm_link_contacts(env)
        trace.terminated = terms["left"]
        trace.truncated = truncs["left"]
        step += 1
    return trace


@pytest.fixture(scope="session")
def mujoco_env():
    env = parallel_env(backend="mujoco")
    yield env
    env.close()


@pytest.fixture(scope="session")
def robosuite_env():
    env = parallel_env(backend="robosuite")
    yield env
    env.close()


@pytest.fixture(scope="session")
def robosuite_scripted(robosuite_env) -> Trace:
    """The scripted lift, closed loop, on robosuite (one 200-step robosuite episode for the session)."""
    return run_episode(robosuite_env, ScriptedLift(robosuite_env.model))
