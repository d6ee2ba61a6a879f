"""What only the team can measure, as ordinary SB3 callbacks of the agents' models.

An AEN estimates the partners' actions because an agent never sees them; the coordinator does, so it can
say how good the estimate is. :class:`AENErrorCallback` logs ``aen/mse_vs_true``, the mean squared error of
the AEN's estimate against the partners' true executed actions, next to the agent's training curves. The
:class:`~sb3_aen.multiagent.Coordinator` adds one to the callbacks of every model that has an AEN
(``estimate_partner_actions`` and ``has_aen``: not the ITD3 ablation) in each ``learn``.

Per step the callback only keeps the observation and the true partner actions (two appends); the AEN is
evaluated in one batch on the step after which the model dumps its logs, so the value lands in that dump.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_aen.multiagent import sb3_rollout
from sb3_aen.multiagent.views import AgentViewSpec

# Steps of (observation, true partner action) kept per agent; older ones fall out of the estimate.
AEN_DIAG_WINDOW = 2048


def has_aen(model: Any) -> bool:
    """Whether ``model`` estimates its partners' actions (AENTD3, AENSAC; not the ITD3 ablation, not TD3)."""
    return hasattr(model, "estimate_partner_actions") and bool(getattr(model, "has_aen", True))


class AENErrorCallback(BaseCallback):
    """Logs ``aen/mse_vs_true`` of an agent with an AEN, in the partners' action units, at each log dump.

    The value is the error over the steps since the last dump (at most :data:`AEN_DIAG_WINDOW`). It reads
    what :meth:`Coordinator.learn <sb3_aen.multiagent.Coordinator.learn>` puts in the agent's callback
    locals: ``joint_actions`` (every agent's executed action) and ``dones``; the observation the action was
    chosen on is ``model._last_obs`` until the transition is stored. The dump rule is SB3's
    (``collect_rollouts``): after every ``log_interval``-th episode.

    :param spec: the agent's view (whose ``partner_actions`` pick the partners' actions, in the AEN's order).
    :param window: steps kept at most.
    """

    def __init__(self, spec: AgentViewSpec, window: int = AEN_DIAG_WINDOW) -> None:
        super().__init__()
        self.spec = spec
        self.observations: deque[np.ndarray] = deque(maxlen=window)
        self.true_actions: deque[np.ndarray] = deque(maxlen=window)
        self.log_interval: int | None = None

    def _on_training_start(self) -> None:
        self.log_interval = self.locals.get("log_interval")

    def _on_step(self) -> bool:
        self.observations.append(sb3_rollout.acted_on(self.model)[0])
        self.true_actions.append(self.spec.partner_actions(self.locals["joint_actions"]))
        if bool(self.locals["dones"][0]) and self.log_interval is not None:
            # the episode this step ends is number episodes_done + 1; SB3 dumps after every log_interval-th
            if (sb3_rollout.episodes_done(self.model) + 1) % self.log_interval == 0:
                self.record()
        return True

    def record(self) -> None:
        """Log the error over the kept steps and start a new window (nothing if no step was kept)."""
        if not self.observations:
            return
        estimate = self.model.estimate_partner_actions(np.stack(self.observations))  # type: ignore[attr-defined]
        true = np.stack(self.true_actions)
        self.model.logger.record("aen/mse_vs_true", float(np.mean((np.asarray(estimate).reshape(true.shape) - true) ** 2)))
        self.observations.clear()
        self.true_actions.clear()
