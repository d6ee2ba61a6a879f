"""The joint view of a multi-agent task: the agents' parts joined into one observation and one action, and split back.

Three parts of sb3-aen see a multi-agent task through one vector, and they must agree bit for bit: the
centralized single-learner envs (:class:`~sb3_aen.multiagent.CentralizedEnv`, ``sb3_aen/TwoArmLift-v0``: the
paper's centralized TD3 baseline), each agent's view in a team (:mod:`sb3_aen.multiagent.views`: its own
observation first, then its partners'), and the rl-zoo3 team facade, which is handed the centralized
observation and must cut it back into the agents' parts (:class:`sb3_aen.zoo.TeamStructure`). The convention
lives here once:

- observation: each agent's observation in agent order, then the shared features (if any); float32;
- action: each agent's action in the same order; float32, unless the caller asks for another dtype;
- spaces: the parts' bounds concatenated into one float32 ``Box``.

An agent's view in a team is the same join with the agent moved to the front (:meth:`JointView.seen_by`).

This module imports neither a learner nor an env (numpy and gymnasium only), so ``sb3_aen.envs`` may use it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Self

import numpy as np
from gymnasium import spaces


def flat_box(space: Any, what: str) -> spaces.Box:
    """``space`` if it is a flat (1-D) gymnasium ``Box``; else ``TypeError`` naming ``what``."""
    if not isinstance(space, spaces.Box):
        raise TypeError(
            f"{what} is {space!r}; the coordinator supports only gymnasium Box spaces "
            "(flatten Dict/Tuple observations and use continuous actions)"
        )
    if len(space.shape) != 1:
        raise TypeError(f"{what} is a Box of shape {space.shape}; only flat (1-D) Box spaces are supported")
    return space


def shared_space_of(env: Any) -> spaces.Box | None:
    """The env's shared-feature space (``env.shared_observation_space``), or ``None`` if it has none."""
    space = getattr(env, "shared_observation_space", None)
    if space is None:
        return None
    if not callable(getattr(env, "shared_observation", None)):
        raise TypeError(
            f"{type(env).__name__} has a shared_observation_space but no shared_observation() method to read it"
        )
    return flat_box(space, f"{type(env).__name__}.shared_observation_space")


def concat_boxes(boxes: Sequence[spaces.Box]) -> spaces.Box:
    """One float32 ``Box`` whose bounds are the parts' bounds, concatenated in order."""
    low = np.concatenate([b.low.astype(np.float32) for b in boxes])
    high = np.concatenate([b.high.astype(np.float32) for b in boxes])
    return spaces.Box(low=low, high=high, dtype=np.float32)


def join_parts(parts: Iterable[Any]) -> np.ndarray:
    """The parts (one vector each, or batches along axis 0) as float32, concatenated along the last axis."""
    return np.concatenate([np.asarray(p, dtype=np.float32) for p in parts], axis=-1)


def join_observation(obs: Mapping[str, Any], agents: Iterable[str], shared: Any = None) -> np.ndarray:
    """``obs[agent]`` for each of ``agents`` in that order, then ``shared`` unless it is ``None``; float32."""
    parts = [obs[a] for a in agents]
    if shared is not None:
        parts.append(shared)
    return join_parts(parts)


@dataclass(frozen=True)
class JointView:
    """The agents of a multi-agent task, in the order their parts appear in the joint observation and action.

    :param agents: agent names, in joint order.
    :param observation_spaces: each agent's own observation space.
    :param action_spaces: each agent's action space.
    :param shared_space: the shared features appended to the joint observation (``None``: none).
    """

    agents: tuple[str, ...]
    observation_spaces: dict[str, spaces.Box]
    action_spaces: dict[str, spaces.Box]
    shared_space: spaces.Box | None = None

    @classmethod
    def from_parallel_env(cls, env: Any, include_shared: bool = True) -> Self:
        """Read a PettingZoo ``ParallelEnv``: ``possible_agents`` order, flat Box spaces, shared features.

        :param env: the env; its ``shared_observation_space`` (a Box or ``None``) and ``shared_observation()``
            give the shared features.
        :param include_shared: append the env's shared features, if it has any.
        """
        agents = tuple(getattr(env, "possible_agents", None) or ())
        if not agents:
            raise TypeError(f"{type(env).__name__} has no possible_agents: expected a PettingZoo ParallelEnv")
        if len(set(agents)) != len(agents):
            raise ValueError(f"duplicate agent names in possible_agents: {list(agents)}")
        obs = {a: flat_box(env.observation_space(a), f"observation space of agent {a!r}") for a in agents}
        act = {a: flat_box(env.action_space(a), f"action space of agent {a!r}") for a in agents}
        shared = shared_space_of(env) if include_shared else None
        return cls(agents, obs, act, shared)

    def seen_by(self, agent: str) -> JointView:
        """The view of one team member: ``agent`` first, then the others in this view's order (its partners)."""
        if agent not in self.agents:
            raise ValueError(f"unknown agent {agent!r}; the agents are {list(self.agents)}")
        order = (agent, *(a for a in self.agents if a != agent))
        return JointView(order, self.observation_spaces, self.action_spaces, self.shared_space)

    # -- sizes and spaces ---------------------------------------------------------------------------------------
    @property
    def observation_dim(self) -> int:
        shared = self.shared_space.shape[0] if self.shared_space is not None else 0
        return sum(self.observation_spaces[a].shape[0] for a in self.agents) + shared

    @property
    def action_dim(self) -> int:
        return sum(self.action_spaces[a].shape[0] for a in self.agents)

    def joint_observation_space(self) -> spaces.Box:
        parts = [self.observation_spaces[a] for a in self.agents]
        return concat_boxes(parts + ([self.shared_space] if self.shared_space is not None else []))

    def joint_action_space(self) -> spaces.Box:
        return concat_boxes([self.action_spaces[a] for a in self.agents])

    def action_slices(self) -> dict[str, slice]:
        """Where each agent's action lies in the joint action."""
        out, start = {}, 0
        for agent in self.agents:
            n = self.action_spaces[agent].shape[0]
            out[agent] = slice(start, start + n)
            start += n
        return out

    # -- joining and splitting ------------------------------------------------------------------------------------
    def join_observation(self, obs: Mapping[str, Any], shared: Any = None) -> np.ndarray:
        """``{agent: observation}`` (one, or batches) and the shared features -> the joint observation (float32)."""
        if self.shared_space is None:
            shared = None
        elif shared is None:
            raise ValueError(f"the joint observation of {list(self.agents)} includes shared features, but none were given")
        return join_observation(obs, self.agents, shared)

    def split_observation(self, joint_obs: Any) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
        """Joint observation (one, or a batch along axis 0) -> ``({agent: own obs}, shared or None)``, float32."""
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

    def join_actions(self, actions: Mapping[str, Any]) -> np.ndarray:
        """``{agent: action}`` (one, or batches) -> the joint action (float32)."""
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action for agents {missing}")
        return join_parts(actions[a] for a in self.agents)

    def split_action(self, joint_action: Any, dtype: Any = np.float32) -> dict[str, np.ndarray]:
        """Joint action (one, or a batch along axis 0) -> ``{agent: action}`` as ``dtype`` (views of one array).

        :param joint_action: the joint action.
        :param dtype: the parts' dtype (the two-arm lift steps its physics with float64 commands).
        """
        act = np.asarray(joint_action, dtype=dtype)
        if act.shape[-1:] != (self.action_dim,):
            raise ValueError(
                f"joint action has shape {act.shape}; expected (..., {self.action_dim}) ({list(self.agents)} order)"
            )
        return {agent: act[..., s] for agent, s in self.action_slices().items()}
