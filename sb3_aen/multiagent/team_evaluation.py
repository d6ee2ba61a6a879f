"""Evaluate a team on a PettingZoo env: mean/std episode return and success rate."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sb3_aen.common.rollout import rollout, team_actor


@dataclass
class TeamEvaluation:
    """Result of :func:`evaluate_team`.

    :param mean_return: mean team return; the team return of an episode is the sum over steps of the
        agents' mean reward (for a shared reward: the shared return, not counted once per agent).
    :param std_return: standard deviation of the team returns.
    :param success_rate: fraction of episodes whose final ``infos[agent]["is_success"]`` was true for every
        agent that reported it; ``None`` if the env never reports ``is_success``.
    :param mean_length: mean episode length in steps.
    :param episode_returns: the team return of each episode.
    :param episode_lengths: the length of each episode.
    """

    mean_return: float
    std_return: float
    success_rate: float | None
    mean_length: float
    episode_returns: list[float] = field(default_factory=list)
    episode_lengths: list[int] = field(default_factory=list)


def evaluate_team(
    coordinator: Any,
    env: Any,
    n_episodes: int = 10,
    deterministic: bool = True,
    seed: int | None = None,
) -> TeamEvaluation:
    """Run the team's policies on ``env`` for ``n_episodes`` episodes (no learning, no exploration noise), one
    :func:`~sb3_aen.common.rollout.rollout` each.

    :param coordinator: a :class:`~sb3_aen.multiagent.Coordinator` (anything with ``predict`` and ``agents``).
    :param env: a PettingZoo ``ParallelEnv`` with the same agents and spaces as the training env (use a
        separate instance: evaluation must not disturb the training episode).
    :param n_episodes: number of episodes.
    :param deterministic: deterministic policies (the usual way to evaluate).
    :param seed: seed of the first reset, for reproducible evaluations.
    :return: a :class:`TeamEvaluation`.
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    if env is coordinator.env:
        raise ValueError("evaluate_team() needs its own env instance; stepping the training env would corrupt its episode")
    returns: list[float] = []
    lengths: list[int] = []
    successes: list[bool] = []
    act = team_actor(coordinator, env, deterministic)
    for k in range(n_episodes):
        episode = rollout(env, act, seed=seed if k == 0 else None)
        returns.append(episode.episode_return)
        lengths.append(episode.length)
        flags = [bool(i["is_success"]) for i in episode.infos.values() if isinstance(i, dict) and "is_success" in i]
        if flags:
            successes.append(all(flags))
    return TeamEvaluation(
        mean_return=float(np.mean(returns)),
        std_return=float(np.std(returns)),
        success_rate=float(np.mean(successes)) if successes else None,
        mean_length=float(np.mean(lengths)),
        episode_returns=returns,
        episode_lengths=lengths,
    )
