"""The centralized single-learner view (the paper's TD3 baseline), registered as ``sb3_aen/TwoArmLift-v0``.

Observation: ``[left 6 joint angles, right 6 joint angles]`` (12, rad), followed by the shared
features ``[pot height (m), tilt (rad)]`` when ``shared_features=True`` (14). Action:
``[left 3 velocities, right 3 velocities]`` (6, rad/s, within +-0.04). ``info`` is the left agent's
info (the task's measurements are the same for both agents); ``action_clipped`` is true if either
half was clipped.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from sb3_aen.common.joint_view import JointView
from sb3_aen.envs.two_arm_lift.env import TwoArmLiftParallelEnv
from sb3_aen.envs.two_arm_lift.task import AGENTS


class CentralizedTwoArmLift(gym.Env):
    """gymnasium view of :class:`TwoArmLiftParallelEnv` with joint observation and joint action.

    Keyword arguments are those of :func:`sb3_aen.envs.two_arm_lift.parallel_env`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, **kwargs: Any) -> None:
        self.parallel = TwoArmLiftParallelEnv(**kwargs)
        self.metadata = {**type(self).metadata, "render_fps": self.parallel.metadata["render_fps"]}
        self.render_mode = self.parallel.render_mode
        self.joint_view = JointView.from_parallel_env(self.parallel)  # AGENTS order, then the shared features
        self.observation_space = self.joint_view.joint_observation_space()
        self.action_space = self.joint_view.joint_action_space()

    @property
    def delta(self) -> float:
        """Safety limit (m) on ``|d_t - d_0|``; settable on a live env."""
        return self.parallel.delta

    @delta.setter
    def delta(self, value: float) -> None:
        self.parallel.set_delta(value)

    def set_delta(self, value: float) -> None:
        """Change the safety limit (m); ``ValueError`` unless > 0."""
        self.parallel.set_delta(value)

    @property
    def force_limit(self) -> float | None:
        """Handle-force limit (N, or None); settable on a live env."""
        return self.parallel.force_limit

    @force_limit.setter
    def force_limit(self, value: float | None) -> None:
        self.parallel.set_force_limit(value)

    def set_force_limit(self, value: float | None) -> None:
        """Change the handle-force limit (N; None removes it); ``ValueError`` unless > 0 or None."""
        self.parallel.set_force_limit(value)

    @property
    def model(self):
        return self.parallel.model

    def _joint_obs(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        shared = self.parallel.shared_observation() if self.joint_view.shared_space is not None else None
        return self.joint_view.join_observation(obs, shared)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.action_space.seed(seed)
        obs, infos = self.parallel.reset(seed=seed, options=options)
        return self._joint_obs(obs), dict(infos[AGENTS[0]])

    def step(self, action):
        raw = np.asarray(action)
        if raw.dtype.kind not in "iuf":  # strings, bools, objects: refused rather than converted
            raise ValueError(f"action is not numeric: {action!r}")
        action = raw.astype(np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action has shape {action.shape}; expected {self.action_space.shape} ([left 3, right 3])")
        actions = self.joint_view.split_action(action, dtype=np.float64)
        obs, rewards, terms, truncs, infos = self.parallel.step(actions)
        info = dict(infos[AGENTS[0]])
        info["action_clipped"] = any(infos[a]["action_clipped"] for a in AGENTS)
        return self._joint_obs(obs), rewards[AGENTS[0]], terms[AGENTS[0]], truncs[AGENTS[0]], info

    def render(self):
        return self.parallel.render()

    def close(self) -> None:
        self.parallel.close()
