"""Gymnasium ids the zoo plugin adds: the centralized view of the fast cooperative lift.

``sb3_aen/CooperativeLift-v0`` is :class:`~sb3_aen.envs.cooperative.CooperativeLiftEnv` (pure numpy, tens
of thousands of steps per second) seen by one learner: every agent's observation in ``possible_agents``
order, then the shared features ``(bar centre, tilt)``; the joint action is every agent's action in the
same order. It exists so that rl-zoo3 runs (train, ``-optimize``, distributed studies, tests) of the team
algorithms take seconds instead of the MuJoCo lift's minutes. Keyword arguments are the env's
(``n_agents``, ``horizon``, ``shared_features``, ...), e.g. ``--env-kwargs n_agents:3``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from sb3_aen.envs.cooperative import CooperativeLiftEnv
from sb3_aen.multiagent.views import CentralizedEnv

COOPERATIVE_LIFT_ID = "sb3_aen/CooperativeLift-v0"


class CentralizedCooperativeLift(CentralizedEnv):
    """Centralized gymnasium view of :class:`CooperativeLiftEnv`; ``self.parallel`` is the PettingZoo env.

    Keyword arguments are those of :class:`CooperativeLiftEnv`.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(CooperativeLiftEnv(**kwargs), include_shared=True)
        self.parallel = self.env


def register_envs() -> None:
    """Register :data:`COOPERATIVE_LIFT_ID` (idempotent)."""
    if COOPERATIVE_LIFT_ID not in gym.registry:
        gym.register(
            id=COOPERATIVE_LIFT_ID,
            entry_point="sb3_aen.zoo.envs:CentralizedCooperativeLift",
            # the env truncates itself after `horizon` steps
            max_episode_steps=None,
        )


register_envs()

__all__ = ["COOPERATIVE_LIFT_ID", "CentralizedCooperativeLift", "register_envs"]
