"""The periodic evaluation that judges holding: the nominal start plus K perturbed starts (``--eval-starts K``).

Why: one noise-free episode from the nominal start says little about the perturbed starts a team is judged on
(issue 36: every committed seed's ``best/`` was the highest-return nominal lift, and a snapshot that lifts the
nominal start can drop the pot from a quarter of the judge's starts). So each periodic evaluation also runs one
deterministic episode from each of K fixed perturbed starts, on an env instance of its own built like the training
env (same backend, physics and limits) with the judge's ``init_noise``, and ``best/`` is chosen by the starts held
first (:func:`sb3_aen.workflows.run_callbacks.evaluation_rank`).

Which starts: the first K of a bank of their own (``start_bank="eval"``: drawn from another seed than the bank that
training episodes with ``init_noise`` and the judges, ``evaluate --starts``, use), so ``best/`` is never chosen on a
start the team trained on or is judged on.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sb3_aen.workflows.config import ConfigError

DEFAULT_EVAL_STARTS = {"two_arm_lift": 5}
"""``--eval-starts`` when none is given, per env (others: 0). For the lift: 5, measured in
docs/results/eval_starts.md (cost per evaluation and how often the chosen ``best/`` holds on the judge)."""
MAX_EVAL_STARTS = 64
"""At most this many (each costs one episode per evaluation)."""
EVAL_INIT_NOISE = 1.0
"""``init_noise`` of the evaluation's starts, and of the judges' (``sb3-aen evaluate --starts`` reads it here as
``JUDGE_INIT_NOISE``): the documented ranges of :mod:`sb3_aen.envs.two_arm_lift.starts`."""


def resolve_eval_starts(eval_starts: int | None, env: str, backend: str) -> int:
    """``--eval-starts``: the given K checked, or the env's default (0 where perturbed starts do not exist)."""
    if eval_starts is None:
        return DEFAULT_EVAL_STARTS.get(env, 0) if backend == "mujoco" else 0
    if isinstance(eval_starts, bool) or not isinstance(eval_starts, int) or eval_starts < 0:
        raise ConfigError(f"--eval-starts must be a whole number >= 0, got {eval_starts!r}")
    if eval_starts == 0:
        return 0
    if env != "two_arm_lift":
        raise ConfigError(f"--eval-starts needs the two_arm_lift env (the {env} env has no bank of perturbed starts)")
    if backend != "mujoco":
        raise ConfigError("--eval-starts needs the mujoco backend (the robosuite backend replays the nominal start)")
    if eval_starts > MAX_EVAL_STARTS:
        raise ConfigError(f"--eval-starts {eval_starts}: at most {MAX_EVAL_STARTS} (the rest of the bank is the judges')")
    return eval_starts


def eval_start_indices(k: int) -> range:
    """The entries of the evaluation's bank the periodic evaluation starts from: the first ``k``."""
    return range(int(k))


NOISE_FREE = {"init_noise": 0.0, "randomize": None}
"""What every evaluation of the lift turns off of the training env: its perturbed starts and domain randomization
(the periodic one here, the judge's in ``sb3_aen.workflows.evaluation.run_env_kwargs``)."""


def nominal_env_kwargs(env: str, env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The training env's kwargs for the nominal evaluation: on the lift the nominal start, noise-free. (Before
    issue 36 a run trained with ``init_noise`` evaluated start 0 of its training bank under this name.)"""
    return {**dict(env_kwargs), **NOISE_FREE} if env == "two_arm_lift" else dict(env_kwargs)


def starts_env_kwargs(env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The training env's kwargs (backend, physics, limits) with the judge's perturbation scale on the evaluation's
    own bank of starts, no domain randomization."""
    return {**dict(env_kwargs), **NOISE_FREE, "init_noise": EVAL_INIT_NOISE, "start_bank": "eval"}


def starts_summary(summary: Mapping[str, Any]) -> dict[str, Any]:
    """What an evaluation row keeps of the starts' episodes: how many, how many held, the rate."""
    return {
        "starts": int(summary["episodes"]),
        "starts_lifted": int(summary["successes"]),
        "starts_success_rate": float(summary["successes"]) / max(int(summary["episodes"]), 1),
    }


__all__ = [
    "DEFAULT_EVAL_STARTS",
    "EVAL_INIT_NOISE",
    "MAX_EVAL_STARTS",
    "eval_start_indices",
    "nominal_env_kwargs",
    "resolve_eval_starts",
    "starts_env_kwargs",
    "starts_summary",
]
