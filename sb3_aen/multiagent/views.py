"""Per-agent views of a PettingZoo ``ParallelEnv``: the spaces an ordinary SB3 model is built on.

Agent i's view observes ``x = (s^i, s^{p_1}, s^{p_2}, ..., [shared])``: its own observation, then every other
agent's observation in ``env.possible_agents`` order, then the env's shared features if it has any, and acts
with its own action space. The AEN observation layout of the view follows from that order, so it is derived
here instead of being written by hand. The join itself is :class:`~sb3_aen.common.joint_view.JointView`'s, the
one every joint observation in sb3-aen uses: an agent's view is the team's joint view seen by that agent.

A view is a real ``gymnasium.Env`` so that any SB3 algorithm (and tools that inspect envs) can be
constructed on it, but it cannot be stepped on its own: the joint env only moves when every agent has
acted, which is the :class:`~sb3_aen.multiagent.Coordinator`'s job.
"""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from sb3_aen.common.layout import ObservationLayout
from sb3_aen.common.joint_view import JointView, concat_boxes, join_observation, join_parts, shared_space_of

__all__ = [
    "AgentVecEnv", "AgentView", "AgentViewSpec", "CentralizedEnv", "make_view_specs", "make_views", "shared_space_of",
]


@dataclass(frozen=True)
class AgentViewSpec:
    """Everything that defines agent ``agent``'s view of the joint env.

    :param agent: the agent's name.
    :param partners: the other agents, in the order their observations (and actions) appear.
    :param observation_space: Box of x = (own, partners..., shared).
    :param action_space: the agent's own action space.
    :param partner_action_space: Box of the partners' actions concatenated in ``partners`` order
        (what an AEN estimates).
    :param layout: the :class:`ObservationLayout` of x.
    """

    agent: str
    partners: tuple[str, ...]
    observation_space: spaces.Box
    action_space: spaces.Box
    partner_action_space: spaces.Box
    layout: ObservationLayout

    def observation(self, joint_obs: Mapping[str, Any], shared: np.ndarray | None = None) -> np.ndarray:
        """Build x for this agent from the joint observation (one step, or a batch along axis 0)."""
        if not self.layout.shared:
            shared = None
        elif shared is None:
            raise ValueError(f"agent {self.agent!r}'s view includes shared features, but none were given")
        return join_observation(joint_obs, (self.agent, *self.partners), shared)

    def partner_actions(self, joint_action: dict[str, Any]) -> np.ndarray:
        """The partners' actions concatenated in ``partners`` order (the target of an AEN), for one step."""
        return join_parts(np.reshape(joint_action[p], -1) for p in self.partners)


def make_view_specs(env: Any, include_shared: bool = True) -> dict[str, AgentViewSpec]:
    """Derive every agent's view (spaces, partners, AEN layout) from a PettingZoo ``ParallelEnv``.

    :param env: a PettingZoo ``ParallelEnv`` whose agents have flat Box observation and action spaces.
    :param include_shared: append the env's shared features (``shared_observation_space``), if it has any.
    :return: one :class:`AgentViewSpec` per agent, in ``env.possible_agents`` order.
    """
    team = JointView.from_parallel_env(env, include_shared=include_shared)
    shared_dim = team.shared_space.shape[0] if team.shared_space is not None else 0
    specs = {}
    for agent in team.agents:
        view = team.seen_by(agent)
        partners = view.agents[1:]
        obs_space = view.joint_observation_space()
        layout = ObservationLayout.consecutive(
            team.observation_spaces[agent].shape[0], [team.observation_spaces[p].shape[0] for p in partners], shared_dim
        )
        layout.validate(obs_space)
        specs[agent] = AgentViewSpec(
            agent=agent,
            partners=partners,
            observation_space=obs_space,
            action_space=team.action_spaces[agent],
            partner_action_space=concat_boxes([team.action_spaces[p] for p in partners]),
            layout=layout,
        )
    return specs


class AgentView(gym.Env):
    """One agent's view of a multi-agent env as a ``gymnasium.Env``: spaces only, for building SB3 models.

    ``model = TD3("MlpPolicy", view)`` works; ``view.step()`` raises, because the joint env only advances
    when all agents have acted (use :class:`~sb3_aen.multiagent.Coordinator`).

    :param spec: the view's :class:`AgentViewSpec`.
    """

    metadata = {"render_modes": []}

    def __init__(self, spec: AgentViewSpec) -> None:
        super().__init__()
        self.spec_ = spec
        self.agent = spec.agent
        self.observation_space = spec.observation_space
        self.action_space = spec.action_space
        self.partner_action_space = spec.partner_action_space
        self.observation_layout = spec.layout

    def _refuse(self, what: str) -> None:
        raise RuntimeError(
            f"AgentView({self.agent!r}).{what}(): a per-agent view cannot be stepped on its own; the joint env "
            "advances only when every agent has acted. Train the team with sb3_aen.Coordinator(env, models).learn()."
        )

    def reset(self, *, seed: int | None = None, options: dict | None = None):  # type: ignore[override]
        self._refuse("reset")

    def step(self, action):  # type: ignore[override]
        self._refuse("step")


def make_views(env: Any, include_shared: bool = True) -> dict[str, AgentView]:
    """One :class:`AgentView` per agent of ``env`` (see :func:`make_view_specs`).

    Each view carries ``observation_layout`` and ``partner_action_space``, the two extra arguments
    :class:`~sb3_aen.AENTD3` needs::

        views = make_views(env)
        models = {a: AENTD3("MlpPolicy", v, observation_layout=v.observation_layout,
                            partner_action_space=v.partner_action_space) for a, v in views.items()}
    """
    return {a: AgentView(s) for a, s in make_view_specs(env, include_shared).items()}


class AgentVecEnv(VecEnv):
    """The single-env ``VecEnv`` a coordinated model holds as ``model.env``.

    SB3 reads ``num_envs`` and the spaces from ``model.env`` and calls ``reset()`` in ``_setup_learn``; here
    ``reset()`` returns the agent's slice of the observation the coordinator last received from the joint env.
    Stepping it raises: the coordinator steps the joint env.

    :param spec: the agent's view.
    :param coordinator: the owning coordinator (source of the current joint observation).
    :param observation_space: the model's observation space (checked equal to the view's).
    :param action_space: the model's action space (checked equal to the view's).
    """

    def __init__(self, spec: AgentViewSpec, coordinator: Any, observation_space: spaces.Space, action_space: spaces.Space):
        self.render_mode = None  # read by VecEnv.__init__; the joint env does the rendering
        super().__init__(1, observation_space, action_space)
        self.spec_ = spec
        self.agent = spec.agent
        self._coordinator = coordinator

    def reset(self) -> np.ndarray:
        return self._coordinator._current_view(self.agent)[None]

    def step_async(self, actions: np.ndarray) -> None:
        raise RuntimeError(
            f"model.env of agent {self.agent!r} belongs to a Coordinator and cannot be stepped directly: "
            "call coordinator.learn() instead of model.learn()"
        )

    def step_wait(self):
        self.step_async(None)  # type: ignore[arg-type]

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self, attr_name)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list[Any]:
        return [getattr(self, method_name)(*method_args, **method_kwargs)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: Any = None) -> list[bool]:
        return [False]

    def seed(self, seed: int | None = None) -> list[None]:
        # The joint env is seeded by the coordinator; SB3's set_random_seed() calls this.
        return [None]


class CentralizedEnv(gym.Env):
    """The centralized single-learner view of a cooperative ``ParallelEnv``: joint observation, joint action.

    The observation is every agent's observation in ``possible_agents`` order followed by the shared
    features; the action is every agent's action concatenated; the reward is the mean of the agents'
    rewards (the shared reward of a cooperative task). This is the paper's centralized TD3 baseline.

    :param env: a PettingZoo ``ParallelEnv`` with flat Box spaces.
    :param include_shared: append the env's shared features to the observation.
    """

    metadata = {"render_modes": []}

    def __init__(self, env: Any, include_shared: bool = True) -> None:
        super().__init__()
        self.env = env
        self.joint_view = JointView.from_parallel_env(env, include_shared=include_shared)
        self.agents = list(self.joint_view.agents)
        self.observation_space = self.joint_view.joint_observation_space()
        self.action_space = self.joint_view.joint_action_space()

    def _joint(self, obs: dict[str, Any]) -> np.ndarray:
        shared = self.env.shared_observation() if self.joint_view.shared_space is not None else None
        return self.joint_view.join_observation(obs, shared)

    def reset(self, *, seed: int | None = None, options: dict | None = None):  # type: ignore[override]
        super().reset(seed=seed)
        obs, infos = self.env.reset(seed=seed, options=options)
        return self._joint(obs), infos[self.agents[0]] if infos else {}

    def step(self, action):  # type: ignore[override]
        obs, rewards, terms, truncs, infos = self.env.step(self.joint_view.split_action(action))
        reward = float(np.mean([rewards[a] for a in self.agents]))
        terminated = any(terms.values())
        truncated = (not terminated) and any(truncs.values())
        return self._joint(obs), reward, terminated, truncated, dict(infos.get(self.agents[0], {}))

    def close(self) -> None:
        self.env.close()
