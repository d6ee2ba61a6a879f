"""How a centralized (joint) observation/action splits into the agents' parts, and back.

rl-zoo3 only knows single-learner gymnasium envs, so it hands a team the *centralized* view of a multi-agent
task: every agent's observation in ``possible_agents`` order, then the shared features (if any); the joint
action is every agent's action in the same order. That is the convention of
:class:`~sb3_aen.multiagent.CentralizedEnv` and of ``sb3_aen/TwoArmLift-v0``. :class:`TeamStructure` records
it (derived from the PettingZoo env behind the gymnasium env), checks the centralized spaces against it, and
converts between the two forms. It is saved in a team zip, so a loaded team can act without an env.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces


def _box_to_dict(box: spaces.Box) -> dict[str, Any]:
    return {"low": box.low.tolist(), "high": box.high.tolist(), "dtype": str(box.dtype)}


def _box_from_dict(d: dict[str, Any]) -> spaces.Box:
    return spaces.Box(np.asarray(d["low"], dtype=d["dtype"]), np.asarray(d["high"], dtype=d["dtype"]), dtype=d["dtype"])


def _flat_box(space: Any, what: str) -> spaces.Box:
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        raise TypeError(f"{what} is {space!r}; a team needs flat (1-D) gymnasium Box spaces")
    return space


@dataclass(frozen=True)
class TeamStructure:
    """The agents of a multi-agent task and the sizes of their parts of the joint observation and action.

    :param agents: agent names, in the order their parts appear in the joint observation and action.
    :param observation_spaces: each agent's own observation space.
    :param action_spaces: each agent's action space.
    :param shared_space: the shared features appended to the joint observation (``None``: none).
    """

    agents: tuple[str, ...]
    observation_spaces: dict[str, spaces.Box]
    action_spaces: dict[str, spaces.Box]
    shared_space: spaces.Box | None

    @classmethod
    def from_parallel_env(cls, env: Any) -> TeamStructure:
        """Read the structure of a PettingZoo ``ParallelEnv`` (``possible_agents``, spaces, shared features)."""
        agents = tuple(getattr(env, "possible_agents", None) or ())
        if not agents:
            raise TypeError(f"{type(env).__name__} has no possible_agents: expected a PettingZoo ParallelEnv")
        obs = {a: _flat_box(env.observation_space(a), f"observation space of agent {a!r}") for a in agents}
        act = {a: _flat_box(env.action_space(a), f"action space of agent {a!r}") for a in agents}
        shared = getattr(env, "shared_observation_space", None)
        if shared is not None:
            shared = _flat_box(shared, f"{type(env).__name__}.shared_observation_space")
        return cls(agents, obs, act, shared)

    # -- sizes ------------------------------------------------------------------------------------------
    @property
    def observation_dim(self) -> int:
        shared = self.shared_space.shape[0] if self.shared_space is not None else 0
        return sum(s.shape[0] for s in self.observation_spaces.values()) + shared

    @property
    def action_dim(self) -> int:
        return sum(s.shape[0] for s in self.action_spaces.values())

    def _bounds(self, parts: list[spaces.Box]) -> tuple[np.ndarray, np.ndarray]:
        low = np.concatenate([p.low for p in parts]).astype(np.float32)
        return low, np.concatenate([p.high for p in parts]).astype(np.float32)

    def joint_observation_space(self) -> spaces.Box:
        parts = [self.observation_spaces[a] for a in self.agents] + ([self.shared_space] if self.shared_space else [])
        low, high = self._bounds(parts)
        return spaces.Box(low, high, dtype=np.float32)

    def joint_action_space(self) -> spaces.Box:
        low, high = self._bounds([self.action_spaces[a] for a in self.agents])
        return spaces.Box(low, high, dtype=np.float32)

    def check_centralized(self, observation_space: Any, action_space: Any, what: str) -> None:
        """Raise ``ValueError`` unless ``what``'s spaces are the joint spaces this structure describes."""
        sizes = ", ".join(
            f"{a}: obs {self.observation_spaces[a].shape[0]} / act {self.action_spaces[a].shape[0]}" for a in self.agents
        )
        shared = f", shared {self.shared_space.shape[0]}" if self.shared_space is not None else ""
        expected_obs, expected_act = self.joint_observation_space(), self.joint_action_space()
        for name, got, expected in (("observation", observation_space, expected_obs), ("action", action_space, expected_act)):
            if not isinstance(got, spaces.Box) or got.shape != expected.shape:
                raise ValueError(
                    f"{what}: its {name} space {got} is not the joint {name} of its agents ({sizes}{shared}); the "
                    f"centralized view must concatenate the agents' parts in {list(self.agents)} order"
                    + (", then the shared features" if name == "observation" and shared else "")
                    + " (a gymnasium wrapper that changes the observation cannot be used with a team)"
                )
            if not (np.allclose(got.low, expected.low) and np.allclose(got.high, expected.high)):
                raise ValueError(
                    f"{what}: its {name} bounds differ from the agents' joint {name} bounds ({list(self.agents)} order)"
                )

    # -- conversion ---------------------------------------------------------------------------------------
    def split_observation(self, joint_obs: Any) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
        """Centralized observation (one, or a batch along axis 0) -> ``({agent: own obs}, shared or None)``."""
        obs = np.asarray(joint_obs, dtype=np.float32)
        if obs.shape[-1:] != (self.observation_dim,):
            raise ValueError(
                f"joint observation has shape {obs.shape}; expected (..., {self.observation_dim}): the agents "
                f"{list(self.agents)}' observations" + (" then the shared features" if self.shared_space else "")
            )
        out, start = {}, 0
        for agent in self.agents:
            n = self.observation_spaces[agent].shape[0]
            out[agent] = obs[..., start : start + n]
            start += n
        shared = obs[..., start:] if self.shared_space is not None else None
        return out, shared

    def split_action(self, joint_action: Any) -> dict[str, np.ndarray]:
        act = np.asarray(joint_action, dtype=np.float32)
        if act.shape[-1:] != (self.action_dim,):
            raise ValueError(
                f"joint action has shape {act.shape}; expected (..., {self.action_dim}) ({list(self.agents)} order)"
            )
        out, start = {}, 0
        for agent in self.agents:
            n = self.action_spaces[agent].shape[0]
            out[agent] = act[..., start : start + n]
            start += n
        return out

    def join_actions(self, actions: dict[str, Any]) -> np.ndarray:
        """``{agent: action}`` (one, or batches) -> the centralized action."""
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action for agents {missing}")
        return np.concatenate([np.asarray(actions[a], dtype=np.float32) for a in self.agents], axis=-1)

    def action_slices(self) -> dict[str, slice]:
        out, start = {}, 0
        for agent in self.agents:
            n = self.action_spaces[agent].shape[0]
            out[agent] = slice(start, start + n)
            start += n
        return out

    # -- persistence --------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "agents": list(self.agents),
            "observation_spaces": {a: _box_to_dict(s) for a, s in self.observation_spaces.items()},
            "action_spaces": {a: _box_to_dict(s) for a, s in self.action_spaces.items()},
            "shared_space": _box_to_dict(self.shared_space) if self.shared_space is not None else None,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TeamStructure:
        return cls(
            tuple(d["agents"]),
            {a: _box_from_dict(s) for a, s in d["observation_spaces"].items()},
            {a: _box_from_dict(s) for a, s in d["action_spaces"].items()},
            _box_from_dict(d["shared_space"]) if d.get("shared_space") else None,
        )

    def same_as(self, other: TeamStructure) -> bool:
        if self.agents != other.agents or (self.shared_space is None) != (other.shared_space is None):
            return False
        if self.shared_space is not None and self.shared_space != other.shared_space:
            return False
        return all(
            self.observation_spaces[a] == other.observation_spaces[a] and self.action_spaces[a] == other.action_spaces[a]
            for a in self.agents
        )
