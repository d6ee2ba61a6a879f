"""The lift's task metrics of an episode: one accumulator for the training log and the evaluations.

:class:`EpisodeMetrics` reads every step's info (the reward, the lifted object's height, tilt, ``|d_t - d_0|``,
the handle force) and gives the episode's row. It is a :class:`~sb3_aen.common.rollout.Recorder` of the one
episode loop (:func:`sb3_aen.common.rollout.rollout`), and :class:`~sb3_aen.callbacks.TaskMetricsCallback` feeds it
from inside SB3's or the Coordinator's training loop, so a training episode and an evaluated episode are measured
by the same code. :func:`measure_episode` is a noise-free evaluation episode (``evaluate_run``, the probes, the
Figure 8 trajectories).

Two rows, both kept bit for bit as published (``episodes.csv`` and ``evaluation.json`` of the shipped runs):

- :meth:`EpisodeMetrics.row` (``episodes.csv``, TaskMetricsCallback): the steps only (the training loop never
  shows the reset's info), running sums and maxima (``max_tilt`` from 0);
- :meth:`EpisodeMetrics.record` (evaluations): the start counts too (``max_height`` / ``max_tilt`` /
  ``max_gripper_dist_dev`` include the reset's measurement, the ``heights`` / ``tilts`` trajectories start there),
  sums and means by numpy (pairwise summation), so ``return`` / ``mean_handle_force`` may differ from the row's
  in the last bits.

Both share ``length``, ``final_height``, ``safety_stop``, ``success`` and the maxima of the steps
(``peak_handle_force``); ``tests/test_rollout.py`` pins where they agree.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from sb3_aen.common.rollout import rollout


def task_height(info: Mapping[str, Any]) -> float | None:
    """The lifted object's height in an info dict: the pot's (two-arm lift) or the bar centre's (cooperative)."""
    for key in ("pot_height", "centre"):
        if key in info and info[key] is not None:
            return float(info[key])
    return None


class EpisodeMetrics:
    """The task measurements of one episode, step by step (a rollout recorder; a fresh one per episode).

    Read from each info by name (an env that does not report one leaves it empty): ``pot_height`` or ``centre``
    (:func:`task_height`), ``tilt``, ``gripper_dist_dev``, ``handle_force_max``, and at the end ``safety_stop``,
    ``force_stop``, ``is_success``, ``sim_unstable``.
    """

    def __init__(self) -> None:
        # running values: the training row
        self.ret = 0.0
        self.length = 0
        self.max_height = -np.inf
        self.max_tilt = 0.0
        self.max_dev = 0.0
        self.max_force = 0.0
        self.force_sum = 0.0
        self.forces = 0  # steps that reported a handle force
        # the trajectory (from the start, when start() was called): the evaluation record
        self.rewards: list[float] = []
        self.heights: list[float | None] = []
        self.tilts: list[float] = []
        self.devs: list[float] = []
        self.force_values: list[float] = []

    def _trace(self, info: Mapping[str, Any]) -> None:
        self.heights.append(task_height(info))
        self.tilts.append(float(info.get("tilt", 0.0) or 0.0))
        if info.get("gripper_dist_dev") is not None:
            self.devs.append(float(info["gripper_dist_dev"]))

    def start(self, info: Mapping[str, Any]) -> None:
        """The reset's info: the first point of the trajectory."""
        self._trace(info)

    def step(self, reward: float, info: Mapping[str, Any], done: bool = False) -> None:
        """One step's (team) reward and info."""
        self.ret += float(reward)
        self.length += 1
        height = task_height(info)
        if height is not None:
            self.max_height = max(self.max_height, height)
        self.max_tilt = max(self.max_tilt, float(info.get("tilt", 0.0) or 0.0))
        self.max_dev = max(self.max_dev, float(info.get("gripper_dist_dev", 0.0) or 0.0))
        force = info.get("handle_force_max")
        if force is not None:
            self.max_force = max(self.max_force, float(force))
            self.force_sum += float(force)
            self.forces += 1
            self.force_values.append(float(force))
        self.rewards.append(float(reward))
        self._trace(info)

    def _ending(self, info: Mapping[str, Any], terminated: bool) -> dict[str, Any]:
        success = info.get("is_success")
        return {
            "length": self.length,
            "final_height": task_height(info),
            "safety_stop": bool(info.get("safety_stop", terminated)),
            "force_stop": bool(info.get("force_stop", False)),
            "success": None if success is None else bool(success),
        }

    def row(self, info: Mapping[str, Any], terminated: bool) -> dict[str, Any]:
        """The training log's row (``episodes.csv``: :data:`~sb3_aen.callbacks.EPISODE_FIELDS` but the counters)
        of the finished episode, from its last info."""
        end = self._ending(info, terminated)
        return {
            "return": self.ret,
            "length": end["length"],
            "final_height": end["final_height"],
            "max_height": None if not np.isfinite(self.max_height) else self.max_height,
            "max_tilt": self.max_tilt,
            "max_gripper_dist_dev": self.max_dev if "gripper_dist_dev" in info else None,
            "safety_stop": end["safety_stop"],
            "success": end["success"],
            "sim_unstable": bool(info.get("sim_unstable", False)),
            "peak_handle_force": self.max_force if self.forces else None,
            "mean_handle_force": self.force_sum / self.forces if self.forces else None,
            "force_stop": end["force_stop"],
        }

    def record(self, info: Mapping[str, Any], terminated: bool) -> dict[str, Any]:
        """The evaluation record of the finished episode (from the start on): the summary
        (:data:`~sb3_aen.workflows.evaluation.SUMMARY_KEYS`) plus the ``heights`` and ``tilts`` trajectories."""
        end = self._ending(info, terminated)
        forces = self.force_values
        return {
            "peak_handle_force": float(np.max(forces)) if forces else None,
            "mean_handle_force": float(np.mean(forces)) if forces else None,
            "return": float(np.sum(self.rewards)),
            "length": end["length"],
            "final_height": end["final_height"],
            "max_height": max((h for h in self.heights if h is not None), default=None),
            "max_tilt": float(np.max(self.tilts)) if self.tilts else 0.0,
            "max_gripper_dist_dev": float(np.max(self.devs)) if self.devs else None,
            "safety_stop": end["safety_stop"],
            "force_stop": end["force_stop"],
            "success": end["success"],
            "heights": self.heights,
            "tilts": self.tilts,
        }


def measure_episode(policy: Any, env: Any, deterministic: bool = True, seed: int | None = None) -> dict[str, Any]:
    """One episode of ``policy`` on ``env`` (a team, an SB3 model or a scripted callable on a PettingZoo or
    gymnasium env: :func:`~sb3_aen.common.rollout.rollout`); returns its :meth:`EpisodeMetrics.record`."""
    metrics = EpisodeMetrics()
    episode = rollout(env, policy, seed=seed, deterministic=deterministic, recorders=[metrics])
    return metrics.record(episode.info, episode.terminated)
