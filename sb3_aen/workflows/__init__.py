"""What ``sb3-aen`` runs, as functions: train, fine-tune, evaluate, plot, record, several seeds (the demo, which
drives the command line itself, is :mod:`sb3_aen.demo`).

The command line (:mod:`sb3_aen.cli`) is a thin layer over these; examples and benchmarks call them directly::

    from sb3_aen.workflows import train_run, finetune_run, evaluate_run, plot_runs
    run = train_run("aen_td3", seed=0, timesteps=150_000, out_dir="runs/aen_td3_s0", backend="mujoco")
    tight = finetune_run(run, deltas=(0.015, 0.01), timesteps=200_000)
    print(evaluate_run(tight)["success"])

Submodules are imported on first use (``import sb3_aen.workflows`` is cheap).
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "ALGOS": "config",
    "BACKENDS": "config",
    "ENVS": "config",
    "ConfigError": "config",
    "ResolvedConfig": "config",
    "load_hyperparams": "config",
    "parse_overrides": "config",
    "RunError": "runs",
    "RunInfo": "runs",
    "read_run": "runs",
    "TrainingStopped": "training",
    "build_model": "training",
    "finetune_run": "training",
    "resolve_run_config": "training",
    "resume_run": "training",
    "train_run": "training",
    "SpaceMismatchError": "evaluation",
    "evaluate_checkpoint": "evaluation",
    "evaluate_policy": "evaluation",
    "evaluate_run": "evaluation",
    "format_table": "evaluation",
    "rollout_single": "evaluation",
    "rollout_team": "evaluation",
    "plot_height_trajectories": "plotting",
    "plot_learning_curves": "plotting",
    "plot_runs": "plotting",
    "parse_seeds": "seeds",
    "run_seeds": "seeds",
    "record_run_video": "video",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"sb3_aen.workflows.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'sb3_aen.workflows' has no attribute {name!r}")
