"""A fast cooperative multi-agent task: several agents lift one bar together and must keep it level.

This is the two-arm lift reduced to its coordination problem, in pure numpy (tens of thousands of steps
per second), for learning tests and benchmarks of multi-agent learners.

Each of ``n_agents`` agents holds one end (or support point) of a rigid bar at height ``z_i``. Agent i
commands a vertical velocity ``a_i`` in ``[-1, 1]``; its actuator moves ``z_i`` by ``speed_i * step * a_i``
per step. The actuators are deliberately *unequal* (``speeds`` defaults to evenly spaced values from 1.0
down to 0.5): identical policies tilt the bar, so each agent has to learn how fast the others go.

* observation of agent i: ``(z_i, g)``: its own height and the goal height ``g`` (drawn per episode).
  The partner's action is a function of the partner's observation, which is why an Action Estimation
  Network can infer it from s^{-i}.
* shared features (``shared_observation()``): bar centre height ``c = mean(z)`` and tilt ``max(z) - min(z)``.
* shared reward ``r = 1 - |c' - g| - tilt_weight * tilt' / max_tilt``: it depends on every agent's action
  through the next heights ``z'`` (the centre through their sum, the tilt through their differences).
* termination: the bar tilts by more than ``max_tilt`` (the analogue of the lift's gripper-distance delta);
  the step then pays ``-termination_penalty``. Truncation after ``horizon`` steps.
* ``infos[agent]["is_success"]`` at the end of an episode: no termination and ``|c - g| < success_tolerance``.

Rewards are mostly positive near the goal, so ending an episode early by tilting the bar never pays.
This module imports neither torch nor any learner: environments stand apart from the algorithms.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv


class CooperativeLiftEnv(ParallelEnv):
    """PettingZoo ``ParallelEnv``: ``n_agents`` agents raise a shared bar to a goal height while keeping it level.

    :param n_agents: number of agents (2 or more); agents are named ``"agent_0"``, ``"agent_1"``, ...
    :param speeds: per-agent actuator gains (``n_agents`` positive floats); default evenly spaced 1.0 .. 0.5.
    :param horizon: steps per episode before truncation.
    :param step_size: height change per step at full command and gain 1.
    :param max_tilt: the episode terminates when ``max(z) - min(z)`` exceeds this.
    :param tilt_weight: weight of the tilt penalty in the reward.
    :param termination_penalty: reward of the step that tilts the bar too far (as a positive number).
    :param success_tolerance: an episode succeeds when the final centre is this close to the goal.
    :param shared_features: expose ``(centre, tilt)`` through ``shared_observation()``; ``False`` sets
        ``shared_observation_space`` to ``None``.
    :param render_mode: only ``None`` is supported.
    """

    metadata = {"name": "cooperative_lift_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self,
        n_agents: int = 2,
        speeds: list[float] | tuple[float, ...] | None = None,
        horizon: int = 40,
        step_size: float = 0.08,
        max_tilt: float = 0.25,
        tilt_weight: float = 0.5,
        termination_penalty: float = 1.0,
        success_tolerance: float = 0.1,
        shared_features: bool = True,
        render_mode: str | None = None,
    ) -> None:
        if int(n_agents) != n_agents or n_agents < 2:
            raise ValueError(f"n_agents must be an integer >= 2, got {n_agents!r}")
        n_agents = int(n_agents)
        if speeds is None:
            speeds = np.linspace(1.0, 0.5, n_agents).tolist()
        speeds_arr = np.asarray(speeds, dtype=np.float64)
        if speeds_arr.shape != (n_agents,) or np.any(speeds_arr <= 0):
            raise ValueError(f"speeds must be {n_agents} positive numbers, got {speeds!r}")
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if max_tilt <= 0:
            raise ValueError(f"max_tilt must be > 0, got {max_tilt}")
        if render_mode is not None:
            raise ValueError(f"CooperativeLiftEnv does not render; render_mode must be None, got {render_mode!r}")
        # Kept so that a team checkpoint can record how to rebuild this env (see Coordinator.save).
        self.init_kwargs: dict[str, Any] = {
            "n_agents": n_agents,
            "speeds": speeds_arr.tolist(),
            "horizon": int(horizon),
            "step_size": float(step_size),
            "max_tilt": float(max_tilt),
            "tilt_weight": float(tilt_weight),
            "termination_penalty": float(termination_penalty),
            "success_tolerance": float(success_tolerance),
            "shared_features": bool(shared_features),
        }
        self.n_agents = n_agents
        self.speeds = speeds_arr
        self.horizon = int(horizon)
        self.step_size = float(step_size)
        self.max_tilt = float(max_tilt)
        self.tilt_weight = float(tilt_weight)
        self.termination_penalty = float(termination_penalty)
        self.success_tolerance = float(success_tolerance)
        self.render_mode = render_mode

        self.possible_agents = [f"agent_{k}" for k in range(n_agents)]
        self.agents: list[str] = []
        # Heights live in [-1, 1]; the goal range keeps |c - g| <= ~1.2 so the per-step reward stays in a
        # range TD3's critics fit easily.
        self._obs_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._act_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._obs_spaces = {a: self._obs_space for a in self.possible_agents}
        self._act_spaces = {a: self._act_space for a in self.possible_agents}
        self.observation_spaces = dict(self._obs_spaces)
        self.action_spaces = dict(self._act_spaces)
        self.shared_observation_space: spaces.Box | None = (
            spaces.Box(np.array([-1.0, 0.0], dtype=np.float32), np.array([1.0, 2.0], dtype=np.float32), dtype=np.float32)
            if shared_features
            else None
        )
        self._rng = np.random.default_rng()
        self._z = np.zeros(n_agents)
        self._goal = 0.0
        self._t = 0

    # -- PettingZoo API ------------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        # The bar starts low and nearly level; a small random tilt so that the agents' heights differ.
        start = self._rng.uniform(-0.6, -0.3)
        self._z = start + self._rng.uniform(-0.05, 0.05, size=self.n_agents)
        self._goal = float(self._rng.uniform(0.2, 0.6))
        self._t = 0
        self.agents = list(self.possible_agents)
        return self._observations(), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("CooperativeLiftEnv.step() called after the episode ended; call reset() first")
        missing = [a for a in self.agents if a not in actions]
        extra = [a for a in actions if a not in self.agents]
        if missing or extra:
            raise ValueError(f"CooperativeLiftEnv.step(): missing actions for {missing}, unknown agents {extra}")
        command = np.array([float(np.asarray(actions[a]).reshape(-1)[0]) for a in self.possible_agents])
        if not np.all(np.isfinite(command)):
            raise ValueError(f"CooperativeLiftEnv.step(): non-finite action {dict(zip(self.possible_agents, command))}")
        command = np.clip(command, -1.0, 1.0)
        self._z = np.clip(self._z + self.speeds * self.step_size * command, -1.0, 1.0)
        self._t += 1

        centre, tilt = self._centre_tilt()
        terminated = tilt > self.max_tilt
        truncated = (not terminated) and self._t >= self.horizon
        if terminated:
            reward = -self.termination_penalty
        else:
            reward = 1.0 - abs(centre - self._goal) - self.tilt_weight * tilt / self.max_tilt
        obs = self._observations()
        info: dict[str, Any] = {"centre": centre, "tilt": tilt, "goal": self._goal}
        if terminated or truncated:
            info["is_success"] = bool(truncated and abs(centre - self._goal) < self.success_tolerance)
        agents = self.agents
        rewards = {a: float(reward) for a in agents}
        terms = {a: bool(terminated) for a in agents}
        truncs = {a: bool(truncated) for a in agents}
        infos = {a: dict(info) for a in agents}
        if terminated or truncated:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def shared_observation(self) -> np.ndarray | None:
        """Features every agent's critic may see: ``(bar centre height, tilt)``; ``None`` if disabled."""
        if self.shared_observation_space is None:
            return None
        centre, tilt = self._centre_tilt()
        return np.array([centre, tilt], dtype=np.float32)

    def state(self) -> np.ndarray:
        return np.concatenate([self._z, [self._goal]]).astype(np.float32)

    def render(self) -> None:
        return None

    def close(self) -> None:
        pass

    # -- task logic ------------------------------------------------------------------------------------
    def _centre_tilt(self) -> tuple[float, float]:
        return float(self._z.mean()), float(self._z.max() - self._z.min())

    def _observations(self) -> dict[str, np.ndarray]:
        return {
            a: np.array([self._z[k], self._goal], dtype=np.float32) for k, a in enumerate(self.possible_agents)
        }


def parallel_env(**kwargs: Any) -> CooperativeLiftEnv:
    """Build a :class:`CooperativeLiftEnv` (the PettingZoo ``parallel_env`` factory convention)."""
    return CooperativeLiftEnv(**kwargs)
