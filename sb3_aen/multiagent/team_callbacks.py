"""Team-level callbacks: SB3 ``BaseCallback`` subclasses whose ``model`` is a :class:`Coordinator`.

Per-agent concerns (a model's own checkpoint, episode limits) stay with SB3's callbacks, given per agent
through ``Coordinator.learn(agent_callbacks=...)``. What needs the whole team lives here: evaluation (a
single agent cannot be evaluated without its partners), team checkpoints, and the progress bar.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EventCallback, ProgressBarCallback

from sb3_aen.multiagent.team_evaluation import evaluate_team

if TYPE_CHECKING:
    from sb3_aen.multiagent.coordinator import Coordinator


class TeamProgressBarCallback(ProgressBarCallback):
    """SB3's tqdm/rich progress bar, counting joint env steps (the team steps one env)."""

    def _on_step(self) -> bool:
        self.pbar.update(1)
        return True


class TeamEvalCallback(EventCallback):
    """``EvalCallback`` for a team: evaluate all agents together every ``eval_freq`` joint steps.

    Logs ``eval/mean_reward``, ``eval/mean_ep_length`` and ``eval/success_rate`` into every agent's logger,
    keeps ``best_mean_reward`` / ``last_mean_reward`` like SB3's ``EvalCallback`` (so
    ``StopTrainingOnRewardThreshold`` works as ``callback_on_new_best``), and saves the best team.

    :param eval_env: a separate PettingZoo env instance with the training env's agents and spaces.
    :param callback_on_new_best: called when a new best mean return is reached.
    :param callback_after_eval: called after every evaluation.
    :param n_eval_episodes: episodes per evaluation.
    :param eval_freq: evaluate every this many joint steps.
    :param log_path: if given, write ``evaluations.npz`` (timesteps, results, ep_lengths, successes) there.
    :param best_model_save_path: if given, save the best team there (``Coordinator.save``).
    :param deterministic: evaluate deterministic policies.
    :param verbose: 1 prints each evaluation.
    """

    def __init__(
        self,
        eval_env: Any,
        callback_on_new_best: BaseCallback | None = None,
        callback_after_eval: BaseCallback | None = None,
        n_eval_episodes: int = 5,
        eval_freq: int = 10_000,
        log_path: str | os.PathLike | None = None,
        best_model_save_path: str | os.PathLike | None = None,
        deterministic: bool = True,
        verbose: int = 1,
    ) -> None:
        super().__init__(callback_after_eval, verbose=verbose)
        self.callback_on_new_best = callback_on_new_best
        if self.callback_on_new_best is not None:
            self.callback_on_new_best.parent = self  # type: ignore[assignment]
        self.eval_env = eval_env
        self.n_eval_episodes = n_eval_episodes
        self.eval_freq = eval_freq
        self.log_path = Path(log_path) if log_path is not None else None
        self.best_model_save_path = Path(best_model_save_path) if best_model_save_path is not None else None
        self.deterministic = deterministic
        self.best_mean_reward = -np.inf
        self.last_mean_reward = -np.inf
        self.evaluations_timesteps: list[int] = []
        self.evaluations_results: list[list[float]] = []
        self.evaluations_length: list[list[int]] = []
        self.evaluations_successes: list[float] = []

    def _init_callback(self) -> None:
        if self.log_path is not None:
            self.log_path.mkdir(parents=True, exist_ok=True)
        if self.callback_on_new_best is not None:
            self.callback_on_new_best.init_callback(self.model)

    def _on_step(self) -> bool:
        if self.eval_freq <= 0 or self.n_calls % self.eval_freq != 0:
            return True
        result = evaluate_team(self.model, self.eval_env, self.n_eval_episodes, deterministic=self.deterministic)
        self.last_mean_reward = result.mean_return
        self.evaluations_timesteps.append(self.num_timesteps)
        self.evaluations_results.append(result.episode_returns)
        self.evaluations_length.append(result.episode_lengths)
        if result.success_rate is not None:
            self.evaluations_successes.append(result.success_rate)
        if self.log_path is not None:
            np.savez(
                self.log_path / "evaluations.npz",
                timesteps=self.evaluations_timesteps,
                results=self.evaluations_results,
                ep_lengths=self.evaluations_length,
                successes=self.evaluations_successes,
            )
        if self.verbose >= 1:
            success = "" if result.success_rate is None else f", success {100 * result.success_rate:.0f}%"
            print(
                f"Team eval num_timesteps={self.num_timesteps}: return {result.mean_return:.2f} +/- "
                f"{result.std_return:.2f}, length {result.mean_length:.1f}{success}"
            )
        self.logger.record("eval/mean_reward", result.mean_return)
        self.logger.record("eval/mean_ep_length", result.mean_length)
        if result.success_rate is not None:
            self.logger.record("eval/success_rate", result.success_rate)
        self.logger.dump(self.num_timesteps)

        continue_training = True
        if result.mean_return > self.best_mean_reward:
            self.best_mean_reward = result.mean_return
            if self.best_model_save_path is not None:
                self.model.save(self.best_model_save_path)  # type: ignore[union-attr]
            if self.callback_on_new_best is not None:
                continue_training = self.callback_on_new_best.on_step()
        if self.callback is not None:
            continue_training = continue_training and self._on_event()
        return continue_training


class TeamCheckpointCallback(BaseCallback):
    """Save the whole team every ``save_freq`` joint steps to ``<save_path>/<name_prefix>_<steps>_steps/``.

    Each checkpoint is a complete :meth:`Coordinator.save` folder (written to a temporary name, then renamed).

    :param save_freq: joint steps between checkpoints.
    :param save_path: parent folder of the checkpoints.
    :param name_prefix: checkpoint folder prefix.
    :param save_replay_buffers: include the replay buffers (for exact resumes; larger).
    :param verbose: 1 prints each checkpoint path.
    """

    def __init__(
        self,
        save_freq: int,
        save_path: str | os.PathLike,
        name_prefix: str = "team",
        save_replay_buffers: bool = False,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if save_freq < 1:
            raise ValueError(f"save_freq must be >= 1, got {save_freq}")
        self.save_freq = save_freq
        self.save_path = Path(save_path)
        self.name_prefix = name_prefix
        self.save_replay_buffers = save_replay_buffers

    def checkpoint_path(self) -> Path:
        return self.save_path / f"{self.name_prefix}_{self.num_timesteps}_steps"

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            team = cast("Coordinator", self.model)  # a team callback: its model is the Coordinator
            path = team.save(self.checkpoint_path(), include_replay_buffers=self.save_replay_buffers)
            if self.verbose >= 1:
                print(f"Saving team checkpoint to {path}")
        return True
