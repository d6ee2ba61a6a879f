"""The public home of sb3-aen's training callbacks (``from sb3_aen.callbacks import DeltaScheduleCallback``).

They live in :mod:`sb3_aen.workflows.run_callbacks`, next to the workflows that use them (they read the lift's
task infos and write the workflows' run files); this module only names them for users.
"""

from sb3_aen.workflows.run_callbacks import (
    EPISODE_FIELDS,
    EVAL_FIELDS,
    DeltaScheduleCallback,
    ForceLimitCallback,
    PeriodicEvalCallback,
    TaskMetricsCallback,
    get_env_delta,
    set_env_delta,
    set_env_force_limit,
    task_height,
)

__all__ = [
    "EPISODE_FIELDS",
    "EVAL_FIELDS",
    "DeltaScheduleCallback",
    "ForceLimitCallback",
    "PeriodicEvalCallback",
    "TaskMetricsCallback",
    "get_env_delta",
    "set_env_delta",
    "set_env_force_limit",
    "task_height",
]
