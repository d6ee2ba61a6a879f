"""rl-zoo3's ``ExperimentManager`` with one fix our users hit: ``--trial-id 0``.

rl-zoo3 2.9 loads a stored trial only ``if self.storage and self.study_name and self.trial_id``, so the
first trial of a study (id 0) is silently ignored and the YAML defaults are trained instead. This subclass
loads it, and refuses ``--trial-id`` without ``--storage`` and ``--study-name`` instead of ignoring it.
"""

from __future__ import annotations

from typing import Any

from rl_zoo3.exp_manager import ExperimentManager


class ZooExperimentManager(ExperimentManager):
    """:class:`rl_zoo3.exp_manager.ExperimentManager` that honours ``--trial-id 0``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if self.trial_id is not None and not (self.storage and self.study_name):
            raise ValueError("--trial-id needs --storage and --study-name (the study the trial belongs to)")

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        if self.trial_id == 0 and self.storage and self.study_name:
            print("Loading from Optuna study (trial 0)...")
            # The trial's values first, then -params from the command line on top (rl-zoo3's order).
            self.custom_hyperparams = {**self.load_trial(self.storage, self.study_name, 0), **(self.custom_hyperparams or {})}
        return super().read_hyperparameters()
