"""One interrupt path for every learner: Ctrl-C / SIGTERM stop training at a step boundary, then a checkpoint.

A job scheduler (or ``kill``) sends SIGTERM, a user Ctrl-C; both must leave a resumable checkpoint, and stopping
mid-step could leave a model half-updated (inside an optimizer step). So the first signal only *requests* a stop
(:class:`StopRequest`); the team loop checks it after each joint step, a single SB3 model through the
:class:`StopOnRequest` callback. The caller then saves and raises :class:`TrainingInterrupted`. A second signal
raises ``KeyboardInterrupt`` at once, so a hung step can still be escaped.

Used by :class:`sb3_aen.multiagent.Coordinator` (teams) and :mod:`sb3_aen.workflows.learners` (single models).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType
from typing import TYPE_CHECKING, cast

from stable_baselines3.common.callbacks import BaseCallback

if TYPE_CHECKING:
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm


class TrainingInterrupted(KeyboardInterrupt):
    """Raised after a Ctrl-C or SIGTERM, once training stopped at a step boundary and its checkpoint was saved.

    It is a ``KeyboardInterrupt``, so scripts that already handle Ctrl-C keep working.

    :param signum: the signal that stopped training.
    :param checkpoint_dir: where the resumable checkpoint was written (``None`` if none was asked for).
    """

    def __init__(self, signum: int, checkpoint_dir: str | None) -> None:
        name = signal.Signals(signum).name
        where = f"; resumable checkpoint in {checkpoint_dir}" if checkpoint_dir else " (no checkpoint_dir was given)"
        super().__init__(f"training stopped by {name}{where}")
        self.signum = signum
        self.checkpoint_dir = checkpoint_dir


class StopRequest:
    """While entered, the first SIGINT / SIGTERM sets :attr:`signum` (a request to stop at the next step boundary).

    Outside the main thread (where Python delivers no signals) it installs nothing. Handlers in place before
    are restored on exit.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self.shielded = False  # while a checkpoint is written: further signals are ignored, not raised
        self._previous: dict[int, object] = {}

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def clear(self) -> int | None:
        """The pending signal (``None`` if none), and no longer pending."""
        signum, self.signum = self.signum, None
        return signum

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        if self.shielded:
            return
        if self.signum is not None:
            raise KeyboardInterrupt(f"second signal {signum}")
        self.signum = signum

    def __enter__(self) -> StopRequest:
        self.signum, self.shielded = None, False
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                try:
                    self._previous[sig] = signal.signal(sig, self._handler)
                except (ValueError, OSError):  # pragma: no cover - e.g. not allowed in this interpreter
                    pass
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._previous.items():
            signal.signal(sig, old)  # type: ignore[arg-type]
        self._previous.clear()


class StopOnRequest(BaseCallback):
    """Ends SB3's ``learn`` after the current step once ``request`` holds a signal (``_on_step`` returns False).

    SB3's off-policy loop asks its callbacks *between* counting a step (``num_timesteps``) and storing its
    transition, so a plain ``return False`` would leave a checkpoint one transition short of its step count.
    Before stopping, this callback finishes the step's bookkeeping the way the loop would have: the episode
    info buffer, the replay buffer (``_store_transition``, which also moves ``_last_obs`` on) and the episode
    counter. The checkpoint then holds every step it counts.
    """

    def __init__(self, request: StopRequest) -> None:
        super().__init__()
        self.request = request

    def _on_step(self) -> bool:
        if not self.request.requested:
            return True
        self._finish_step()
        return False

    def _finish_step(self) -> None:
        loc = self.locals
        needed = ("replay_buffer", "buffer_actions", "new_obs", "rewards", "dones", "infos")
        if not all(k in loc for k in needed) or loc["replay_buffer"] is None:
            return  # not SB3's off-policy rollout (an on-policy learner stores nothing per step here)
        model = cast("OffPolicyAlgorithm", self.model)
        model._update_info_buffer(loc["infos"], loc["dones"])
        model._store_transition(loc["replay_buffer"], loc["buffer_actions"], loc["new_obs"], loc["rewards"],
                                loc["dones"], loc["infos"])
        model._episode_num += int(sum(bool(d) for d in loc["dones"]))


def interrupted(request: StopRequest, save: Callable[[], object] | None) -> TrainingInterrupted:
    """The exception to raise after a requested stop, having called ``save()`` (the checkpoint's path or None).

    Call it inside the ``with request:`` block: a second signal while the checkpoint is written is then ignored
    rather than cutting the save short (the first one already asked for exactly this).
    """
    signum = request.clear()
    assert signum is not None, "interrupted() without a pending signal"
    request.shielded = True
    try:
        path = save() if save is not None else None
    finally:
        request.shielded = False
    return TrainingInterrupted(signum, None if path is None else str(path))


__all__ = ["StopOnRequest", "StopRequest", "TrainingInterrupted", "interrupted"]
