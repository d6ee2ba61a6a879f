"""A small cooperative task for AEN-TD3 tests: the partner is part of the env, acting on its own state.

Agent and partner move points p_i and p_p on a line. The partner follows a fixed nonlinear policy
a^p = f(p_p); the shared reward pays for matching it, r = 1 - ((a^i - a^p) / 0.5)^2 - |p_i - p_p|, so the
reward depends on the partner's action, which the agent never observes. Both start at the same point: an
agent that copies the partner keeps p_i == p_p and can act on its own state alone, as the actor must.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

MAX_SPEED = 0.5


def partner_policy(p: np.ndarray | float) -> np.ndarray | float:
    return MAX_SPEED * np.sin(3.0 * np.asarray(p) + 0.5)


class FixedPartnerEnv(gym.Env):
    """Observation (p_i, p_p); action a^i in [-0.5, 0.5]; 40 steps per episode."""

    metadata = {"render_modes": []}

    def __init__(self, horizon: int = 40, dt: float = 0.1):
        self.observation_space = spaces.Box(-2.0, 2.0, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(-MAX_SPEED, MAX_SPEED, shape=(1,), dtype=np.float32)
        self.partner_action_space = spaces.Box(-MAX_SPEED, MAX_SPEED, shape=(1,), dtype=np.float32)
        self.horizon, self.dt = horizon, dt
        self.last_partner_action = np.zeros(1, dtype=np.float32)

    def _obs(self) -> np.ndarray:
        return np.array([self.p_i, self.p_p], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.p_i = self.p_p = float(self.np_random.uniform(-1.0, 1.0))
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        a_i = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -MAX_SPEED, MAX_SPEED))
        a_p = float(partner_policy(self.p_p))
        self.last_partner_action = np.array([a_p], dtype=np.float32)
        reward = 1.0 - ((a_i - a_p) / MAX_SPEED) ** 2 - abs(self.p_i - self.p_p)
        self.p_i = float(np.clip(self.p_i + a_i * self.dt, -2.0, 2.0))
        self.p_p = float(np.clip(self.p_p + a_p * self.dt, -2.0, 2.0))
        self.t += 1
        return self._obs(), reward, False, self.t >= self.horizon, {"partner_action": self.last_partner_action.copy()}
