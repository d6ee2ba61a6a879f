"""rl-zoo3's ``ExperimentManager`` with two fixes our users hit (rl-zoo3 2.9).

- ``--trial-id 0``: rl-zoo3 loads a stored trial only ``if self.storage and self.study_name and self.trial_id``,
  so the first trial of a study is silently ignored and the YAML defaults are trained instead. This subclass
  loads it, and refuses ``--trial-id`` without ``--storage`` and ``--study-name`` instead of ignoring it.
- ``env_kwargs`` of the YAML file reach the training env but not the evaluation env unless ``--env-kwargs``
  is also given (``eval_env_kwargs`` keeps pointing at the empty command-line dict). On the two-arm lift that
  evaluates on a different observation (``shared_features``) than the team trained on. Here the evaluation
  env gets the training env's kwargs unless ``--eval-env-kwargs`` says otherwise.

``demos`` / ``demo_episodes`` (recorded episodes, ``sb3-aen record``) are read here too: once rl-zoo3 has built
the model (not on ``--trained-agent`` / continued training, whose buffers are their own), every replay buffer
is pre-filled with them, a team's per agent, a centralized model's on the joint view (refused with one line if
the dataset's agents or spaces are not the env's).

And one key of our files it cannot pass on: ``warmup_policy: scripted`` names a controller that sb3-aen's
workflows build on the live env (``sb3-aen train``); rl-zoo3 builds models from keyword arguments only, so the
key is dropped here with a warning (the zoo's warm-up is then ``warmup_action_std``'s Gaussian one).
"""

from __future__ import annotations

import warnings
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

    def setup_experiment(self) -> Any:
        made = super().setup_experiment()
        if made is not None and self._demos is not None and not self.continue_training:
            self._prefill(made[0])
        return made

    def _prefill(self, model: Any) -> None:
        # heavy (cycle: the zoo's adapters import the team facade): only a run with demos reads a dataset
        from sb3_aen.multiagent.demonstrations import add_to_model, describe, load_demonstrations
        from sb3_aen.zoo.adapters import find_parallel_env, single_gym_env

        assert self._demos is not None  # setup_experiment prefills only with demos
        demos = load_demonstrations(self._demos, episodes=self._demo_episodes)
        coordinator = getattr(model, "coordinator", None)
        if coordinator is not None:  # a team (AENTeam): per agent
            n = coordinator.add_demonstrations(demos)
        else:
            n = add_to_model(model, find_parallel_env(single_gym_env(model.get_env())[0]), demos)
        print(f"demonstrations: {describe(demos)}; {n} rows pre-filled per replay buffer")

    def _preprocess_hyperparams(self, hyperparams: dict[str, Any]) -> Any:
        demos = hyperparams.pop("demos", None)
        self._demos = None if demos in (None, "", "none") else str(demos)
        episodes = hyperparams.pop("demo_episodes", None)
        self._demo_episodes = None if episodes in (None, "", "none") else int(episodes)
        warmup = hyperparams.pop("warmup_policy", None)
        if warmup not in (None, "", "none"):
            warnings.warn(
                f"warmup_policy: {warmup} is a sb3-aen workflow option (sb3-aen train); rl-zoo3 cannot build it, "
                "so this run warms up with warmup_action_std only",
                stacklevel=2,
            )
        out = super()._preprocess_hyperparams(hyperparams)
        if self._eval_env_kwargs_args is None:
            self.eval_env_kwargs = self.env_kwargs
        return out
