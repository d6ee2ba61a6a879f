"""Spread each low-rate policy action over several control ticks (paper section 3.3, "Signal Interpolation").

The policy was trained at 4 Hz; the arms want commands at 20 Hz. Holding each 4 Hz action for five ticks
(zero-order hold) makes the velocity jump once every 250 ms, which the paper found to excite
oscillations. Instead, each new action is reached by linear steps from the previous one: with
``ratio = control_rate / policy_rate`` ticks per action, tick ``k = 1..ratio`` of a period commands::

    u_k = a_prev + (k / ratio) * (a_new - a_prev)

so the last tick of a period commands exactly ``a_new``, and the command change per tick is
``|a_new - a_prev| / ratio`` instead of ``|a_new - a_prev|``. The price is latency: the action is
reached one policy period later than under zero-order hold (on average the arm moves at
``a_prev + 0.6 (a_new - a_prev)`` over a 5-tick period instead of ``a_new``).
"""

from __future__ import annotations

import math

import numpy as np


def tick_ratio(policy_rate_hz: float, control_rate_hz: float) -> int:
    """Control ticks per policy action; raise ``ValueError`` unless the rates divide exactly.

    :param policy_rate_hz: rate the policy was trained at (4 Hz in the paper).
    :param control_rate_hz: rate of the control loop (20 Hz in the paper).
    """
    for name, rate in (("policy_rate_hz", policy_rate_hz), ("control_rate_hz", control_rate_hz)):
        if not isinstance(rate, (int, float)) or isinstance(rate, bool) or not math.isfinite(rate) or rate <= 0:
            raise ValueError(f"{name} must be a positive finite number, got {rate!r}")
    ratio = control_rate_hz / policy_rate_hz
    n = round(ratio)
    # A non-integer ratio would make the policy drift against the loop (e.g. 20/6 Hz); refuse it.
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ValueError(
            f"control rate {control_rate_hz} Hz is not a whole multiple of the policy rate {policy_rate_hz} Hz "
            f"(ratio {ratio:.4g}); choose rates that divide, e.g. 4 Hz -> 20 Hz")
    return n


class Interpolator:
    """Turns one policy action per period into ``ratio`` control commands.

    Call :meth:`push` with each new action at the start of a period, then :meth:`step` once per control
    tick. ``interpolate=False`` gives the zero-order hold the paper compares against.

    :param size: length of the action/command vector.
    :param policy_rate_hz: policy rate.
    :param control_rate_hz: control-loop rate; must be a whole multiple of ``policy_rate_hz``.
    :param interpolate: linear interpolation (True) or zero-order hold (False).
    :param initial: the command assumed before the first action (default zeros: the arm at rest).
    """

    def __init__(
        self,
        size: int,
        policy_rate_hz: float = 4.0,
        control_rate_hz: float = 20.0,
        interpolate: bool = True,
        initial: np.ndarray | None = None,
    ) -> None:
        if not isinstance(size, int) or size <= 0:
            raise ValueError(f"size must be a positive integer, got {size!r}")
        self.size = size
        self.ratio = tick_ratio(policy_rate_hz, control_rate_hz)
        self.policy_rate_hz = float(policy_rate_hz)
        self.control_rate_hz = float(control_rate_hz)
        self.interpolate = bool(interpolate)
        self.reset(initial)

    def reset(self, initial: np.ndarray | None = None) -> None:
        """Forget the action history; the next period starts from ``initial`` (zeros by default)."""
        start = np.zeros(self.size) if initial is None else self._check(initial, "initial")
        self._prev = start.copy()
        self._target = start.copy()
        self._k = self.ratio  # the current period is finished: the next step needs a push

    @property
    def needs_action(self) -> bool:
        """True at a period boundary: the loop must :meth:`push` a new action before the next :meth:`step`."""
        return self._k >= self.ratio

    def _check(self, a: np.ndarray, name: str) -> np.ndarray:
        a = np.asarray(a, dtype=np.float64).reshape(-1)
        if a.shape != (self.size,):
            raise ValueError(f"{name}: expected {self.size} values, got shape {a.shape}")
        return a

    def _current(self) -> np.ndarray:
        if not self.interpolate:
            return self._target
        return self._prev + (self._k / self.ratio) * (self._target - self._prev)

    def push(self, action: np.ndarray) -> None:
        """Start a new period heading for ``action``, from the command last sent.

        Starting from the last command (not the last target) keeps the profile continuous if a period
        is cut short by an early push. Non-finite values are passed through unchanged: rejecting them
        is the safety filter's job, and it must see them to count them.
        """
        a = self._check(action, "action")
        self._prev = self._current().copy()
        self._target = a.copy()
        self._k = 0

    def step(self) -> np.ndarray:
        """The command for the next control tick."""
        if self._k >= self.ratio:
            # No new action arrived in time: keep commanding the last target (the period's end value).
            return self._target.copy()
        self._k += 1
        return self._current().copy()
