"""Callbacks for the two-arm lift workflows: tightened-delta fine-tuning, task metrics, noise-free evaluation.

Every callback here is an ordinary SB3 ``BaseCallback`` that works in both places a user trains:

- ``model.learn(callback=...)`` of one SB3 model (its env a ``DummyVecEnv`` or ``SubprocVecEnv`` of the
  centralized ``sb3_aen/TwoArmLift-v0``): the env is reached through ``VecEnv.env_method`` / ``get_attr``,
  so the change happens inside the worker processes too;
- ``Coordinator.learn(callback=...)`` of a team: ``self.model`` is the coordinator, its ``env`` the shared
  PettingZoo env, and ``self.logger`` writes into every agent's logger.

Paper (section 3.3): continue from a trained policy for 200,000 steps at delta = 0.015, then at 0.01::

    model = TD3.load("run/model.zip", env=env)
    model.learn(400_000, reset_num_timesteps=False,
                callback=[DeltaScheduleCallback({0: 0.015, 200_000: 0.01}), TaskMetricsCallback("episodes.csv")])
"""

from __future__ import annotations

import os
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_aen.common.rollout import first_info, team_reward
from sb3_aen.envs.two_arm_lift.task import validate_delta, validate_force_limit
from sb3_aen.multiagent import Coordinator
from sb3_aen.workflows.io import CsvLog, atomic_write_json, read_csv, read_json
from sb3_aen.workflows.episode_metrics import EpisodeMetrics, task_height

EPISODE_FIELDS = (
    "episode",
    "timesteps",
    "return",
    "length",
    "final_height",
    "max_height",
    "max_tilt",
    "max_gripper_dist_dev",
    "safety_stop",
    "success",
    "delta",
    "time_s",
    "sim_unstable",
    "peak_handle_force",
    "mean_handle_force",
    "force_stop",
)
EVAL_FIELDS = (
    "timesteps",
    "episodes",
    "return",
    "length",
    "final_height",
    "max_height",
    "max_tilt",
    "max_gripper_dist_dev",
    "safety_stop",
    "success",
    "delta",
    "sim_unstable",
    "peak_handle_force",
    "mean_handle_force",
    "force_stop",
    # the perturbed starts of --eval-starts (sb3_aen.workflows.holding_eval); empty when K = 0
    "starts",
    "starts_lifted",
    "starts_success_rate",
)


# -- reaching the env's delta -------------------------------------------------------------------------------
def _unwrap_team(env: Any) -> Any:
    # A Coordinator (the "model" of team callbacks) holds the shared env.
    return env.env if isinstance(env, Coordinator) else env


def _call_env_setter(env: Any, method: str, value: Any, needs: str) -> None:
    """``env.<method>(value)`` on a live env: a VecEnv (all workers), a gymnasium env (through its wrappers),
    a PettingZoo env, or a :class:`~sb3_aen.Coordinator`'s env. ``ValueError`` if it has no such method."""
    env = _unwrap_team(env)
    if isinstance(env, VecEnv):
        env.env_method(method, value)
        return
    target = env
    for _ in range(32):  # through gymnasium wrappers to the first object with the method
        if hasattr(type(target), method) or method in getattr(target, "__dict__", {}):
            getattr(target, method)(value)
            return
        inner = getattr(target, "env", None)
        if inner is None or inner is target:
            break
        target = inner
    raise ValueError(f"{type(env).__name__} has no {method}(): {needs} needs the two-arm lift env")


def set_env_delta(env: Any, delta: float) -> None:
    """Set the safety limit on a live env (any kind :func:`_call_env_setter` reaches)."""
    _call_env_setter(env, "set_delta", validate_delta(delta), "the delta schedule")


def set_env_force_limit(env: Any, force_limit: float | None) -> None:
    """Set the handle-force limit (N; None removes it) on a live env, like :func:`set_env_delta`."""
    _call_env_setter(env, "set_force_limit", validate_force_limit(force_limit), "a force limit")


def get_env_delta(env: Any) -> list[float]:
    """The current safety limit of every sub-env (one value for a plain env); ``[]`` if it has none."""
    env = _unwrap_team(env)
    try:
        if isinstance(env, VecEnv):
            return [float(d) for d in env.get_attr("delta")]
        if hasattr(env, "get_wrapper_attr"):
            return [float(env.get_wrapper_attr("delta"))]
        return [float(env.delta)]
    except (AttributeError, TypeError):
        return []


class DeltaScheduleCallback(BaseCallback):
    """Tighten (or change) the env's early-termination threshold delta at given timesteps, while training runs.

    :param schedule: ``{timestep: delta}`` or ``[(timestep, delta), ...]``; at each listed timestep (counted from
        the start of this ``learn`` call when ``relative=True``, else in the model's ``num_timesteps``) the
        limit becomes ``delta`` metres. An entry at 0 applies before the first step.
    :param relative: count timesteps from the start of this ``learn`` call (the natural choice when fine-tuning
        a checkpoint that already has ``num_timesteps``).
    :param envs: more envs to keep in step (e.g. the evaluation env), any kind :func:`set_env_delta` accepts.
    :param scale_noise: also scale every model's exploration noise (its ``action_noise`` sigma) with the limit:
        sigma = sigma_start * delta / delta_start, where ``_start`` is what model and env had when this ``learn``
        began. Gaussian noise N(0, 0.1) on a joint-velocity command trips a 1 cm limit by itself in some episodes
        (docs/RESULTS.md, "Tightened-delta fine-tuning"); noise shrunk with the limit keeps exploring at the same
        share of it. Models without ``action_noise`` (SAC: entropy-driven exploration) are left as they are.
    :param verbose: 1 prints every change.
    """

    def __init__(
        self,
        schedule: Mapping[int, float] | Iterable[tuple[int, float]],
        relative: bool = True,
        envs: Sequence[Any] = (),
        verbose: int = 0,
        scale_noise: bool = False,
    ) -> None:
        super().__init__(verbose)
        items = list(schedule.items()) if isinstance(schedule, Mapping) else list(schedule)
        if not items:
            raise ValueError("the delta schedule is empty; give at least one (timestep, delta)")
        parsed = []
        for item in items:
            try:
                step, delta = item
            except (TypeError, ValueError):
                raise ValueError(f"delta schedule entries must be (timestep, delta), got {item!r}") from None
            if int(step) != step or step < 0:
                raise ValueError(f"delta schedule timesteps must be integers >= 0, got {step!r}")
            parsed.append((int(step), validate_delta(delta)))
        self.schedule: list[tuple[int, float]] = sorted(parsed)
        self.relative = relative
        self.envs = list(envs)
        self.scale_noise = bool(scale_noise)
        self.current_delta: float | None = None
        self.history: list[tuple[int, float]] = []
        self._start = 0
        self._next = 0
        self._noise_start: list[tuple[Any, np.ndarray]] = []  # (noise object, its sigma when learn began)
        self._delta_start: float | None = None

    def _capture_noise(self) -> None:
        deltas = get_env_delta(self.training_env if not _is_team(self.model) else self.model)
        self._delta_start = deltas[0] if deltas else None
        self._noise_start = [(n, np.array(n._sigma, dtype=np.float64, copy=True))
                             for m in models_of(self.model) for n in _gaussian_noises(getattr(m, "action_noise", None))]

    def _rescale_noise(self, delta: float) -> None:
        if not self._noise_start or not self._delta_start:
            return
        factor = delta / self._delta_start
        for noise, sigma in self._noise_start:
            noise._sigma = sigma * factor
        self.logger.record("task/noise_std", float(np.mean(self._noise_start[0][1]) * factor))

    def _apply(self, delta: float) -> None:
        set_env_delta(self.training_env if not _is_team(self.model) else self.model, delta)
        for env in self.envs:
            set_env_delta(env, delta)
        if self.scale_noise:
            self._rescale_noise(delta)
        self.current_delta = delta
        self.history.append((int(self.num_timesteps), delta))
        self.logger.record("task/delta", delta)
        if self.verbose >= 1:
            print(f"DeltaSchedule: delta = {delta:g} m from timestep {self.num_timesteps}")

    def _advance(self) -> None:
        elapsed = self.num_timesteps - self._start
        due = None
        while self._next < len(self.schedule) and self.schedule[self._next][0] <= elapsed:
            due = self.schedule[self._next][1]
            self._next += 1
        if due is not None and due != self.current_delta:
            self._apply(due)

    def _on_training_start(self) -> None:
        self.num_timesteps = int(self.model.num_timesteps)
        self._start = self.num_timesteps if self.relative else 0
        self._next = 0
        if self.scale_noise:
            self._capture_noise()
        self._advance()

    def _on_step(self) -> bool:
        self._advance()
        return True


class ForceLimitCallback(BaseCallback):
    """Set the env's handle-force limit when training starts (a fine-tuning stage's limit, beside its delta).

    :param force_limit: newtons, or None to remove the limit.
    :param envs: more envs to keep in step (e.g. the evaluation env).
    :param verbose: 1 prints the change.
    """

    def __init__(self, force_limit: float | None, envs: Sequence[Any] = (), verbose: int = 0) -> None:
        super().__init__(verbose)
        self.force_limit = validate_force_limit(force_limit)
        self.envs = list(envs)

    def _on_training_start(self) -> None:
        set_env_force_limit(self.training_env if not _is_team(self.model) else self.model, self.force_limit)
        for env in self.envs:
            set_env_force_limit(env, self.force_limit)
        if self.force_limit is not None:
            self.logger.record("task/force_limit", self.force_limit)
        if self.verbose >= 1:
            print(f"ForceLimit: {self.force_limit} N from timestep {self.model.num_timesteps}")

    def _on_step(self) -> bool:
        return True


def _gaussian_noises(noise: Any) -> list[Any]:
    """The noise objects with a ``_sigma`` inside SB3's action noise (``VectorizedActionNoise`` holds one per env)."""
    if noise is None:
        return []
    inner = getattr(noise, "noises", None)
    if inner is not None:
        return [n for sub in inner for n in _gaussian_noises(sub)]
    return [noise] if hasattr(noise, "_sigma") else []


def _is_team(model: Any) -> bool:
    return isinstance(model, Coordinator)


def models_of(model: Any) -> list[Any]:
    """The SB3 models a callback's ``model`` stands for: a team's (``Coordinator``), or the one model itself."""
    return list(model.models.values()) if _is_team(model) else [model]


# -- per-episode task metrics ------------------------------------------------------------------------------
class TaskMetricsCallback(BaseCallback):
    """Per-episode task metrics into SB3's logger (and optionally a CSV row per episode).

    Logged under ``task/`` at the end of every episode (means over the last ``window`` episodes, like SB3's
    ``rollout/ep_rew_mean``): ``pot_height_max``, ``pot_height_final``, ``tilt_max`` (rad),
    ``gripper_dist_dev_max`` (|d_t - d_0|, m), ``success_rate``, ``safety_violation_rate``, and ``delta`` (the
    current limit). Works with one SB3 model (any number of envs) and with a team.

    :param csv_path: if given, one row per episode (:data:`EPISODE_FIELDS`) is appended there.
    :param window: episodes averaged in the logged rates.
    :param verbose: 0 silent.
    """

    def __init__(self, csv_path: str | os.PathLike | None = None, window: int = 100, verbose: int = 0) -> None:
        super().__init__(verbose)
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self.csv_path = Path(csv_path) if csv_path is not None else None
        self.window = window
        self.episodes: list[dict[str, Any]] = []
        self._recent: deque[dict[str, Any]] = deque(maxlen=window)
        self._current: list[EpisodeMetrics] = []
        self._csv: CsvLog | None = None
        self._t0 = time.time()
        self._episode_index = 0

    def _on_training_start(self) -> None:
        n = 1 if _is_team(self.model) else int(self.training_env.num_envs)
        self._current = [EpisodeMetrics() for _ in range(n)]
        if self.csv_path is not None and self._csv is None:
            self._csv = CsvLog(self.csv_path, EPISODE_FIELDS)
            # continue the episode numbering of an existing file (a resumed run)
            self._episode_index = len(read_csv(self.csv_path))

    def _on_training_end(self) -> None:
        if self._csv is not None:
            self._csv.close()
            self._csv = None

    def _steps(self) -> list[tuple[int, float, Mapping[str, Any], bool, bool]]:
        """(env index, reward, info, done, terminated) of this step."""
        loc = self.locals
        if _is_team(self.model):
            info = first_info(loc.get("infos") or {})
            reward = team_reward(loc.get("rewards") or {})
            terms = loc.get("terminations") or {}
            return [(0, reward, info, bool(loc.get("done")), any(terms.values()))]
        infos, rewards, dones = loc["infos"], np.asarray(loc["rewards"]).reshape(-1), np.asarray(loc["dones"]).reshape(-1)
        out = []
        for i, info in enumerate(infos):
            done = bool(dones[i])
            terminated = done and not info.get("TimeLimit.truncated", False)
            out.append((i, float(rewards[i]), info, done, terminated))
        return out

    def _delta(self, index: int) -> float | None:
        deltas = get_env_delta(self.model if _is_team(self.model) else self.training_env)
        if not deltas:
            return None
        return deltas[index] if index < len(deltas) else deltas[0]

    def _on_step(self) -> bool:
        for i, reward, info, done, terminated in self._steps():
            ep = self._current[i]
            ep.step(reward, info, done)
            if not done:
                continue
            row = ep.row(info, terminated)
            self._episode_index += 1
            row.update(
                episode=self._episode_index,
                timesteps=int(self.num_timesteps),
                delta=self._delta(i),
                time_s=round(time.time() - self._t0, 3),
            )
            self.episodes.append(row)
            self._recent.append(row)
            if self._csv is not None:
                self._csv.write(row)
            self._current[i] = EpisodeMetrics()
            self._record()
        return True

    def _record(self) -> None:
        recent = list(self._recent)

        def mean(key: str) -> float | None:
            values = [float(r[key]) for r in recent if r.get(key) is not None]
            return float(np.mean(values)) if values else None

        for key, name in (
            ("max_height", "pot_height_max"),
            ("final_height", "pot_height_final"),
            ("max_tilt", "tilt_max"),
            ("max_gripper_dist_dev", "gripper_dist_dev_max"),
            ("success", "success_rate"),
            ("safety_stop", "safety_violation_rate"),
            ("force_stop", "force_stop_rate"),
            ("sim_unstable", "sim_unstable_rate"),
            ("peak_handle_force", "handle_force_peak"),
        ):
            value = mean(key)
            if value is not None:
                self.logger.record(f"task/{name}", value)
        if recent[-1].get("delta") is not None:
            self.logger.record("task/delta", recent[-1]["delta"])
        self.logger.record("task/episodes", self._episode_index)


# -- periodic noise-free evaluation ----------------------------------------------------------------------------
class PeriodicEvalCallback(BaseCallback):
    """Every ``eval_freq`` timesteps, call ``evaluate(model)`` and log its summary (``eval/...``), CSV and JSON.

    ``first_success_timesteps`` is the first evaluation whose success rate reaches 0.5 (for the deterministic
    two-arm lift and one episode: the first noise-free success).

    ``evaluate`` returns a dict with (some of) :data:`EVAL_FIELDS` (``return``, ``success``, ``final_height``...);
    the workflows pass a noise-free rollout on a separate env instance. One episode suffices for the two-arm
    lift: the env and its reset are deterministic.

    :param evaluate: ``model -> dict`` (``model`` is the SB3 model or the team's coordinator).
    :param eval_freq: timesteps between evaluations (``<= 0``: only at the end).
    :param csv_path: append one row per evaluation here.
    :param json_path: rewrite the whole list of evaluations here (atomically) after each one.
    :param at_start: also evaluate before the first step.
    :param at_end: also evaluate when training ends (unless that timestep was just evaluated).
    :param on_evaluation: called as ``on_evaluation(model, row)`` after every evaluation (e.g. snapshots).
    :param on_best: called as ``on_best(model, row)`` after each evaluation that beats every earlier one
        (:func:`evaluation_rank`: more perturbed starts held, then a nominal success, then the higher return; ties
        keep the earlier), e.g. to save the model as the run's best checkpoint (what the workflows do). ``best`` /
        ``best_timesteps`` hold that evaluation.
    :param verbose: 1 prints each evaluation.
    """

    def __init__(
        self,
        evaluate: Callable[[Any], Mapping[str, Any]],
        eval_freq: int = 5000,
        csv_path: str | os.PathLike | None = None,
        json_path: str | os.PathLike | None = None,
        at_start: bool = False,
        at_end: bool = True,
        on_best: Callable[[Any, Mapping[str, Any]], None] | None = None,
        on_evaluation: Callable[[Any, Mapping[str, Any]], None] | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.evaluate = evaluate
        self.on_best = on_best
        self.on_evaluation = on_evaluation
        self.best: dict[str, Any] | None = None
        self.eval_freq = int(eval_freq)
        self.csv_path = Path(csv_path) if csv_path is not None else None
        self.json_path = Path(json_path) if json_path is not None else None
        self.at_start = at_start
        self.at_end = at_end
        self.evaluations: list[dict[str, Any]] = []
        self.first_success_timesteps: int | None = None
        self._next = 0
        self._pending: int | None = None  # timesteps of an evaluation due, run at the next callback
        self._csv: CsvLog | None = None

    def _on_training_start(self) -> None:
        self.num_timesteps = int(self.model.num_timesteps)
        if self.json_path is not None and self.json_path.is_file() and not self.evaluations:
            try:  # a resumed run keeps its earlier evaluations
                self.evaluations = list(read_json(self.json_path).get("evaluations", []))
            except (ValueError, AttributeError):
                self.evaluations = []
            for row in self.evaluations:
                if _succeeded(row) and self.first_success_timesteps is None:
                    self.first_success_timesteps = int(row["timesteps"])
                if _beats(row, self.best):
                    self.best = row
        if self.csv_path is not None and self._csv is None:
            self._csv = CsvLog(self.csv_path, EVAL_FIELDS)
        if self.eval_freq > 0:
            self._next = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq
        if self.at_start:
            self._run(self.num_timesteps)

    @property
    def best_timesteps(self) -> int | None:
        """Timesteps of the best evaluation so far (see ``on_best``), None before the first one."""
        return None if self.best is None else int(self.best["timesteps"])

    def _on_step(self) -> bool:
        # An evaluation due at step T runs at the next callback, i.e. after the gradient steps that follow env
        # step T (SB3 and the Coordinator both call on_step before training): it evaluates the policy trained on
        # T steps, the one a checkpoint saved at T holds. Run at once, the last evaluation of a run would miss
        # the final update, and on the lift's contact-rich physics one update can turn a lift into a drop.
        if self._pending is not None:
            self._run(self._pending)
            self._pending = None
        if self.eval_freq > 0 and self.num_timesteps >= self._next:
            while self._next <= self.num_timesteps:
                self._next += self.eval_freq
            self._pending = int(self.num_timesteps)
        return True

    def _on_training_end(self) -> None:
        self.num_timesteps = int(self.model.num_timesteps)
        if self._pending is not None:
            self._run(self._pending)
            self._pending = None
        if self.at_end and (not self.evaluations or int(self.evaluations[-1]["timesteps"]) != self.num_timesteps):
            self._run(self.num_timesteps)
        if self._csv is not None:
            self._csv.close()
            self._csv = None

    def _run(self, timesteps: int) -> None:
        result = dict(self.evaluate(self.model))
        row = {k: result.get(k) for k in EVAL_FIELDS}
        row["timesteps"] = int(timesteps)
        self.evaluations.append(row)
        if _succeeded(row) and self.first_success_timesteps is None:
            self.first_success_timesteps = int(timesteps)
        if _beats(row, self.best):
            self.best = row
            if self.on_best is not None:
                self.on_best(self.model, row)
        if self.on_evaluation is not None:
            self.on_evaluation(self.model, row)
        for key in ("return", "length", "final_height", "max_height", "max_tilt", "success", "safety_stop", "force_stop",
                    "starts_lifted", "starts_success_rate"):
            value = row.get(key)
            if value is not None:
                self.logger.record(f"eval/{key}", float(value))
        if self._csv is not None:
            self._csv.write(row)
        if self.json_path is not None:
            atomic_write_json(
                self.json_path,
                {
                    "first_success_timesteps": self.first_success_timesteps,
                    "best_timesteps": self.best_timesteps,
                    "evaluations": self.evaluations,
                },
            )
        if self.verbose >= 1:
            held = f", starts held {row['starts_lifted']}/{row['starts']}" if row.get("starts") else ""
            print(
                f"eval @ {timesteps}: return {row.get('return')}, final height {row.get('final_height')}, "
                f"success {row.get('success')}{held}"
            )
        self.logger.record("time/total_timesteps", int(timesteps), exclude="tensorboard")
        self.logger.dump(timesteps)


def evaluation_rank(row: Mapping[str, Any]) -> tuple[int, bool, float]:
    """How evaluations are ranked for ``best/``: the perturbed starts held (``--eval-starts``; 0 without them),
    then the nominal start's success, then its return. Holding comes first because the judge is the perturbed
    starts: a higher nominal return says little about them (issue 36)."""
    value = row.get("return")
    held = row.get("starts_lifted")
    return int(held or 0), _succeeded(row), float(value) if value is not None else float("-inf")


def _beats(row: Mapping[str, Any], best: Mapping[str, Any] | None) -> bool:
    return best is None or evaluation_rank(row) > evaluation_rank(best)


def _succeeded(row: Mapping[str, Any]) -> bool:
    # ``success`` of an evaluation is a rate over its episodes (0 or 1 for the deterministic two-arm lift)
    return row.get("success") is not None and float(row["success"]) >= 0.5


__all__ = [
    "EPISODE_FIELDS",
    "EVAL_FIELDS",
    "DeltaScheduleCallback",
    "ForceLimitCallback",
    "PeriodicEvalCallback",
    "TaskMetricsCallback",
    "evaluation_rank",
    "get_env_delta",
    "set_env_delta",
    "set_env_force_limit",
    "task_height",
]
