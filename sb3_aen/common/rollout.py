"""One episode of a policy on an env: the loop that every evaluation, video and plot of sb3-aen runs.

``rollout(env, policy, seed=..., recorders=[...])`` resets ``env``, steps ``policy`` until the episode ends (or
``max_steps``) and returns an :class:`Episode`: its length, team return, last info and how it ended. What an
episode is *measured* by is not the loop's business: recorders (:class:`Recorder`: ``start(info)`` after the reset,
``step(reward, info, done)`` after every step) watch it, e.g. the lift's task metrics
(:class:`sb3_aen.workflows.episode_metrics.EpisodeMetrics`) or the frames of a video (:class:`FrameRecorder`).

Envs: a PettingZoo ``ParallelEnv`` (the team reward of a step is the agents' mean reward; the info is the first
agent's; the episode ends when any agent terminates or truncates, or no agent is left) or a gymnasium ``Env``.

Policies (:func:`as_actor`):

- a team (anything with ``models`` and ``predict``, e.g. :class:`~sb3_aen.Coordinator`): each agent acts on its
  own view, given the env's shared features when the team uses them (:func:`team_actor`);
- one SB3 model (``predict``): on a gymnasium env it acts on the env's observation; on a ``ParallelEnv`` on the
  joint view, the agents' observations and the shared features joined by :class:`JointView` and its action split
  back (:func:`joint_actor`: the centralized baseline on the team's env);
- any other callable, ``obs -> action`` (``{agent: obs} -> {agent: action}`` on a ``ParallelEnv``, e.g. the
  scripted lift); its ``reset()``, if it has one, is called after every env reset.

This module imports no learner and no env (numpy and gymnasium only), so ``sb3_aen.envs`` may use it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from sb3_aen.common.joint_view import JointView

Actor = Callable[[Any], Any]


class Recorder(Protocol):
    """Watches an episode of :func:`rollout`."""

    def start(self, info: Mapping[str, Any]) -> None:
        """After the reset, with the reset's info (the first agent's on a ``ParallelEnv``)."""

    def step(self, reward: float, info: Mapping[str, Any], done: bool) -> None:
        """After every step: the (team) reward, the step's info, whether the episode ended with it."""


@dataclass
class Episode:
    """How an episode of :func:`rollout` went.

    :param length: steps taken.
    :param episode_return: the sum of the step rewards, added in step order (a team's: of the agents' mean reward).
    :param info: the last info (of the reset if no step was taken): the first agent's on a ``ParallelEnv``.
    :param infos: on a ``ParallelEnv``, the last step's infos of every agent (``{}`` before the first step or on
        a gymnasium env).
    :param terminated: the episode ended by termination (of any agent).
    :param truncated: ... by truncation (of any agent); both false when ``max_steps`` cut it short.
    """

    length: int = 0
    episode_return: float = 0.0
    info: Mapping[str, Any] = field(default_factory=dict)
    infos: Mapping[str, Any] = field(default_factory=dict)
    terminated: bool = False
    truncated: bool = False


def is_parallel_env(env: Any) -> bool:
    """A PettingZoo ``ParallelEnv`` (``possible_agents``, dict actions), not a gymnasium ``Env``."""
    return not isinstance(env, gym.Env) and hasattr(env, "possible_agents")


def team_reward(rewards: Mapping[str, Any]) -> float:
    """A team step's reward: the agents' mean reward (a shared reward counted once), 0 without rewards."""
    return float(np.mean(list(rewards.values()))) if rewards else 0.0


def first_info(infos: Mapping[str, Any], default: Mapping[str, Any] | None = None) -> Mapping[str, Any]:
    """The first agent's info of a ``ParallelEnv`` step (the team's info: the lift reports the same to both)."""
    return next(iter(infos.values())) if infos else ({} if default is None else default)


def team_actor(team: Any, env: Any, deterministic: bool = True) -> Actor:
    """``{agent: obs} -> {agent: action}`` of a team (``predict(obs, deterministic=, shared_obs=)``) on ``env``."""
    shared_on = getattr(team, "uses_shared_features", False)

    def act(obs: Any) -> Any:
        shared = np.asarray(env.shared_observation(), dtype=np.float32) if shared_on else None
        return team.predict(obs, deterministic=deterministic, shared_obs=shared)

    return act


def joint_actor(model: Any, env: Any, deterministic: bool = True) -> Actor:
    """``{agent: obs} -> {agent: action}`` of one model on the joint view of the ``ParallelEnv`` ``env``
    (:meth:`JointView.from_parallel_env`: the agents' observations in ``possible_agents`` order, then the shared
    features), its action split back per agent in its own dtype."""
    view = JointView.from_parallel_env(env)

    def act(obs: Any) -> Any:
        shared = env.shared_observation() if view.shared_space is not None else None
        action, _ = model.predict(view.join_observation(obs, shared), deterministic=deterministic)
        return view.split_action(action, dtype=np.asarray(action).dtype)

    return act


def model_actor(model: Any, deterministic: bool = True) -> Actor:
    """``obs -> action`` of an SB3 model (``predict``) on a gymnasium env."""

    def act(obs: Any) -> Any:
        action, _ = model.predict(obs, deterministic=deterministic)
        return action

    return act


def as_actor(policy: Any, env: Any, deterministic: bool = True) -> Actor:
    """What ``policy`` does on ``env``, as one ``obs -> action`` function (see the module docstring)."""
    if is_parallel_env(env):
        if hasattr(policy, "models"):
            return team_actor(policy, env, deterministic)
        if hasattr(policy, "predict"):
            return joint_actor(policy, env, deterministic)
    elif hasattr(policy, "predict"):
        return model_actor(policy, deterministic)
    if not callable(policy):
        raise TypeError(f"cannot run {type(policy).__name__}: expected a team, an SB3 model (predict) or a callable")
    return policy


def _resets_itself(policy: Any) -> bool:
    # a team or a model keeps no episode state; a scripted policy (a plain callable) may
    return callable(getattr(policy, "reset", None)) and not hasattr(policy, "models") and not hasattr(policy, "predict")


def rollout(
    env: Any,
    policy: Any,
    *,
    seed: int | None = None,
    deterministic: bool = True,
    recorders: Iterable[Recorder] = (),
    max_steps: int | None = None,
) -> Episode:
    """Run one episode of ``policy`` on ``env``.

    :param env: a PettingZoo ``ParallelEnv`` or a gymnasium ``Env`` (a separate instance from any training env).
    :param policy: a team, an SB3 model or a callable (:func:`as_actor`).
    :param seed: seed of the reset.
    :param deterministic: deterministic actions (teams and models).
    :param recorders: told of the reset and of every step (:class:`Recorder`), in this order.
    :param max_steps: stop after this many steps (default: at the episode's end).
    :return: the :class:`Episode`.
    """
    recorders = list(recorders)
    parallel = is_parallel_env(env)
    act = as_actor(policy, env, deterministic)
    obs, reset_info = env.reset(seed=seed)
    if _resets_itself(policy):
        policy.reset()
    episode = Episode(info=first_info(reset_info) if parallel else reset_info)
    for recorder in recorders:
        recorder.start(episode.info)
    while (max_steps is None or episode.length < max_steps) and (not parallel or env.agents):
        if parallel:
            obs, rewards, terms, truncs, infos = env.step(act(obs))
            reward = team_reward(rewards)
            episode.info, episode.infos = first_info(infos, episode.info), infos
            episode.terminated, episode.truncated = any(terms.values()), any(truncs.values())
            done = episode.terminated or episode.truncated or not env.agents
        else:
            obs, reward, terminated, truncated, episode.info = env.step(act(obs))
            reward = float(reward)
            episode.terminated, episode.truncated = bool(terminated), bool(truncated)
            done = episode.terminated or episode.truncated
        episode.length += 1
        episode.episode_return += reward
        for recorder in recorders:
            recorder.step(reward, episode.info, done)
        if done:
            break
    return episode


class FrameRecorder:
    """The frames of an episode (``env.render()``): after the reset, after every ``every``-th step and after the
    last step.

    :param env: the env, made to render (``render_mode="rgb_array"``).
    :param every: keep every ``every``-th step's frame (software rendering costs ~0.2-0.6 s a frame on a CPU).
    """

    def __init__(self, env: Any, every: int = 1) -> None:
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        self.env, self.every = env, int(every)
        self.frames: list[Any] = []
        self._steps = 0

    def start(self, info: Mapping[str, Any]) -> None:
        self.frames, self._steps = [self.env.render()], 0

    def step(self, reward: float, info: Mapping[str, Any], done: bool) -> None:
        self._steps += 1
        if self._steps % self.every == 0 or done:
            self.frames.append(self.env.render())
