"""The pieces of SB3's ``OffPolicyAlgorithm.collect_rollouts`` that the team loop runs per model (issue 41 item 3).

SB3 has no public call for "one step of this model's rollout with an env step made elsewhere": its
``collect_rollouts`` owns the env. The :class:`~sb3_aen.multiagent.Coordinator` therefore runs the body of that
loop itself, for every model around one joint env step, through the model's private members. Each of those
members is named once, here, in the order ``collect_rollouts`` uses them, so an SB3 upgrade is checked in one
place: read ``collect_rollouts`` of the new version against these functions, then raise :data:`CHECKED_AGAINST`
(``tests/test_sb3_rollout.py`` fails when the installed SB3 is newer than it, and checks the functions against
SB3's own loop on a single-agent env).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.utils import should_collect_more_steps

#: the stable-baselines3 release whose ``collect_rollouts`` and ``_setup_learn`` these functions were read against
CHECKED_AGAINST = "2.9.2"


def detach_env(model: Any) -> None:
    """The model acts on the team's view of the env: no VecNormalize of its own, no observation of its own yet."""
    model._vec_normalize_env = None
    model._last_obs = None


def forget_observation(model: Any) -> None:
    """A new episode starts: SB3's ``_setup_learn`` then reads the model's view of the fresh reset."""
    model._last_obs = None


def acted_on(model: Any) -> np.ndarray:
    """The observation the model's current action was chosen on (until its transition is stored)."""
    return model._last_obs


def episodes_done(model: Any) -> int:
    """The model's finished episodes (what SB3's log interval counts)."""
    return model._episode_num


def setup_learn(model: Any, total_timesteps: int, callback: Any, reset_num_timesteps: bool,
                tb_log_name: str) -> tuple[int, Any]:
    """``learn``'s set-up (counters, logger, the callback list); no progress bar (the team has one)."""
    return model._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, False)


def sample_action(model: Any) -> tuple[np.ndarray, np.ndarray]:
    """(env action, buffer action) for one env: warm-up or the policy with its noise, as ``collect_rollouts``."""
    return model._sample_action(model.learning_starts, model.action_noise, 1)


def store_step(model: Any, buffer_action: np.ndarray, new_obs: np.ndarray, rewards: np.ndarray, dones: np.ndarray,
               infos: list[dict[str, Any]]) -> None:
    """What ``collect_rollouts`` does after a step its callbacks let through: the info buffer, the transition, the
    progress and ``_on_step``."""
    model._update_info_buffer(infos, dones)
    model._store_transition(model.replay_buffer, buffer_action, new_obs, rewards, dones, infos)
    model._update_current_progress_remaining(model.num_timesteps, model._total_timesteps)
    model._on_step()


def end_episode(model: Any, log_interval: int | None) -> None:
    """An episode of the model's (single) env ended: count it, reset the action noise, dump the logs when due."""
    model._episode_num += 1
    if model.action_noise is not None:
        model.action_noise.reset()
    if log_interval is not None and model._episode_num % log_interval == 0:
        model.dump_logs()


def rollout_complete(model: Any, steps: int, episodes: int) -> bool:
    """Whether the model's rollout is over after ``steps`` steps and ``episodes`` episodes (its ``train_freq``)."""
    return not should_collect_more_steps(model.train_freq, steps, episodes)
