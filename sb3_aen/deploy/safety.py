"""The last gate before a command reaches an arm (paper section 3.3, acceleration safety mechanism).

:class:`SafetyFilter` takes the command the interpolator proposes for this tick and returns the command
that may be sent, or a request to stop. In order:

1. **Non-finite** (NaN/inf anywhere): stop. Nothing sensible can be sent.
2. **Gripper-distance margin**: if the state reports ``gripper_dist_dev`` (``|d_t - d_0|``, metres)
   above ``gripper_delta`` (the training ``delta``, 0.02 / 0.015 / 0.01 m), stop.
3. **Force limit** (``force_limit``, N; off by default): a measured force above it, a non-finite or a
   missing reading, or one not refreshed for ``max_force_age_s``, stops (:mod:`sb3_aen.deploy.force`).
4. **Joint-position limits, hard**: a measured angle outside ``[q_min, q_max]`` stops the robot.
5. **Velocity limit**: each joint is clipped to ``+-max_velocity`` (counted as ``velocity_clipped``).
6. **Change limit** (the paper's acceleration filter): if any joint's command differs from the command
   last sent by more than ``max_delta`` (rad/s per tick, i.e. an acceleration of
   ``max_delta * control_rate``), the command is *refused* (counted as ``delta_refused``) and, by
   ``delta_mode``:

   - ``"hold"`` (default, the paper's rule: the unsafe signal "is excluded from execution"): the last
     sent command is sent again. A refusal streak longer than ``max_refusal_streak`` ticks stops the
     robot, because holding a velocity forever is itself unsafe;
   - ``"ramp"``: the last sent command moves toward the proposal by at most ``max_delta`` per joint,
     so the arm still follows, at the allowed acceleration;
   - ``"off"``: nothing is refused, exceedances are only counted (``delta_exceeded``), for comparisons.
7. **Joint-position limits, soft**: a joint that would cross a limit within the next tick
   (``q + u * dt``) has its velocity moved toward zero by at most ``max_delta`` (counted as
   ``position_limited``), so it decelerates within the change limit instead of jumping to zero.

So every command this filter lets through is finite, within ``+-max_velocity`` and, unless
``delta_mode="off"``, within ``max_delta`` of the previous one. A stop is the one exception: it is a
request to the backend to bring the arm to rest (``speedStop`` on a UR, zero velocity in simulation),
and after a stop the reference for the change limit is zero.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from sb3_aen.deploy.force import DEFAULT_MAX_FORCE_AGE_S, ForceWatchdog, validate_force_limit_n

DELTA_MODES = ("hold", "ramp", "off")
DELTA_TOL = 1e-12


@dataclass(frozen=True)
class SafetyLimits:
    """Limits for a flat command vector of joint velocities (rad/s).

    Scalars apply to every joint; arrays give one value per commanded joint.

    :param max_velocity: absolute velocity limit per joint (rad/s). The paper's actions stay within 0.04.
    :param max_delta: largest allowed command change between two consecutive ticks (rad/s).
        The default, 0.02 rad/s per 20 Hz tick (0.4 rad/s^2), passes every interpolated command a
        +-0.04 policy can produce (a full reversal spread over 5 ticks changes 0.08 / 5 = 0.016 per
        tick) and refuses the zero-order-hold jumps above 0.02 that the paper's filter exists for.
    :param delta_mode: ``"hold"``, ``"ramp"`` or ``"off"``; see the module docstring.
    :param max_refusal_streak: consecutive refused ticks after which the robot is stopped (``hold`` only).
    :param q_min: lower joint-position limits (rad) of the commanded joints, or ``None``.
    :param q_max: upper joint-position limits (rad), or ``None``.
    :param gripper_delta: stop when ``gripper_dist_dev`` exceeds this (m), or ``None`` to ignore.
    :param force_limit: stop when an arm's measured force exceeds this (N), or ``None`` (default) for no force
        limit; the backend must then report forces (:mod:`sb3_aen.deploy.force`).
    :param max_force_age_s: a force reading not refreshed for this long (s) stops the robot.
    """

    max_velocity: float | np.ndarray = 0.04
    max_delta: float | np.ndarray = 0.02
    delta_mode: str = "hold"
    max_refusal_streak: int = 10
    q_min: np.ndarray | None = None
    q_max: np.ndarray | None = None
    gripper_delta: float | None = 0.02
    force_limit: float | None = None
    max_force_age_s: float = DEFAULT_MAX_FORCE_AGE_S

    def __post_init__(self) -> None:
        if self.delta_mode not in DELTA_MODES:
            raise ValueError(f"delta_mode must be one of {DELTA_MODES}, got {self.delta_mode!r}")
        for name in ("max_velocity", "max_delta"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if not (np.all(np.isfinite(v)) and np.all(v > 0)):
                raise ValueError(f"{name} must be positive and finite, got {getattr(self, name)!r}")
        if not isinstance(self.max_refusal_streak, int) or self.max_refusal_streak < 1:
            raise ValueError(f"max_refusal_streak must be a positive integer, got {self.max_refusal_streak!r}")
        if (self.q_min is None) != (self.q_max is None):
            raise ValueError("give both q_min and q_max, or neither")
        if self.q_min is not None and not np.all(np.asarray(self.q_min) < np.asarray(self.q_max)):
            raise ValueError("q_min must be below q_max for every joint")
        if self.gripper_delta is not None and not (math.isfinite(self.gripper_delta) and self.gripper_delta > 0):
            raise ValueError(f"gripper_delta must be positive, got {self.gripper_delta!r}")
        validate_force_limit_n(self.force_limit, "force_limit")
        if not (isinstance(self.max_force_age_s, (int, float)) and math.isfinite(self.max_force_age_s)
                and self.max_force_age_s > 0):
            raise ValueError(f"max_force_age_s must be a positive number of seconds, got {self.max_force_age_s!r}")


@dataclass
class SafetyResult:
    """What the filter decided for one tick.

    :param command: the command to send (finite, within limits); zeros when ``stop``.
    :param refused: the proposal was refused by the change limit this tick.
    :param stop: the robot must be stopped; ``reason`` says why.
    :param reason: short machine-readable reason (``"delta"``, ``"nonfinite"``, ``"gripper_margin"``...).
    :param detail: for a force stop, which arm and what it measured.
    """

    command: np.ndarray
    refused: bool = False
    stop: bool = False
    reason: str = ""
    detail: str = ""
    notes: list[str] = field(default_factory=list)


class SafetyFilter:
    """Stateful filter over a flat command vector; see the module docstring for the rules.

    :param size: number of commanded joints.
    :param limits: the limits to enforce.
    :param control_rate_hz: loop rate, used to predict the next joint positions.
    """

    def __init__(self, size: int, limits: SafetyLimits | None = None, control_rate_hz: float = 20.0) -> None:
        self.size = int(size)
        self.limits = limits or SafetyLimits()
        self.dt = 1.0 / float(control_rate_hz)
        self._vmax = np.broadcast_to(np.asarray(self.limits.max_velocity, dtype=np.float64), (self.size,)).copy()
        self._dmax = np.broadcast_to(np.asarray(self.limits.max_delta, dtype=np.float64), (self.size,)).copy()
        self._qmin: np.ndarray | None
        self._qmax: np.ndarray | None
        if self.limits.q_min is not None:
            self._qmin = np.broadcast_to(np.asarray(self.limits.q_min, dtype=np.float64), (self.size,)).copy()
            self._qmax = np.broadcast_to(np.asarray(self.limits.q_max, dtype=np.float64), (self.size,)).copy()
        else:
            self._qmin = self._qmax = None
        self.counts: Counter[str] = Counter()
        self.force_watchdog = (ForceWatchdog(self.limits.force_limit, self.dt, self.limits.max_force_age_s)
                               if self.limits.force_limit is not None else None)
        self.reset()

    def reset(self) -> None:
        """Start from rest: the reference for the change limit is zero velocity."""
        self.last_sent = np.zeros(self.size)
        self.refusal_streak = 0
        if self.force_watchdog is not None:
            self.force_watchdog.reset()

    def notify_stopped(self) -> None:
        """The robot was stopped (by this filter or the loop): it is at rest now."""
        self.reset()

    def _stop(self, reason: str, detail: str = "") -> SafetyResult:
        self.counts[f"stop_{reason}"] += 1
        self.notify_stopped()
        return SafetyResult(command=np.zeros(self.size), stop=True, reason=reason, detail=detail)

    def _hard_stop(self, u: np.ndarray, q: np.ndarray | None, gripper_dist_dev: float | None) -> str:
        """The reason to stop now, or ``""``."""
        if not np.all(np.isfinite(u)):
            return "nonfinite"
        gd = self.limits.gripper_delta
        if gripper_dist_dev is not None and gd is not None and not (math.isfinite(gripper_dist_dev)
                                                                     and gripper_dist_dev <= gd):
            return "gripper_margin"
        if q is not None and self._qmin is not None:
            if not np.all(np.isfinite(q)) or np.any(q < self._qmin) or np.any(q > self._qmax):
                return "position_limit"
        return ""

    def _change_limit(self, u: np.ndarray, result: SafetyResult) -> np.ndarray | None:
        """Apply the change limit; ``None`` means the refusal streak calls for a stop."""
        step = u - self.last_sent
        # DELTA_TOL: 0.04 - 0.03 is 0.010000000000000002 in floats; a step of exactly max_delta passes.
        if not np.any(np.abs(step) > self._dmax + DELTA_TOL):
            self.refusal_streak = 0
            return u
        self.counts["delta_exceeded"] += 1
        mode = self.limits.delta_mode
        if mode == "off":
            return u
        self.counts["delta_refused"] += 1
        result.refused, result.reason = True, "delta"
        if mode == "ramp":
            return self.last_sent + np.clip(step, -self._dmax, self._dmax)
        self.refusal_streak += 1
        if self.refusal_streak > self.limits.max_refusal_streak:
            return None
        return self.last_sent.copy()

    def _slow_near_limits(self, u: np.ndarray, q: np.ndarray, result: SafetyResult) -> np.ndarray:
        q_next = q + u * self.dt
        crossing = ((q_next > self._qmax) & (u > 0)) | ((q_next < self._qmin) & (u < 0))
        if not np.any(crossing):
            return u
        self.counts["position_limited"] += 1
        result.notes.append("position_limited")
        if self.limits.delta_mode == "off":
            return np.where(crossing, 0.0, u)
        # Decelerate toward zero within the change limit rather than jump: the jump would be the very
        # acceleration spike the change limit exists to prevent.
        slowed = self.last_sent + np.clip(-self.last_sent, -self._dmax, self._dmax)
        # Never let the slowed value push harder than the proposal did.
        return np.where(crossing & (np.abs(slowed) < np.abs(u)), slowed, u)

    def filter(
        self,
        proposal: np.ndarray,
        q: np.ndarray | None = None,
        gripper_dist_dev: float | None = None,
        force: Mapping[str, float] | None = None,
        force_stamps: Mapping[str, float] | None = None,
    ) -> SafetyResult:
        """Decide what to send this tick.

        :param proposal: the command the interpolator wants to send (rad/s per commanded joint).
        :param q: measured positions of the commanded joints (rad), for the position limits.
        :param gripper_dist_dev: measured ``|d_t - d_0|`` (m), for the gripper margin.
        :param force: arm -> measured force (N), for the force limit.
        :param force_stamps: arm -> when each force was measured (s, the arm's clock), for its age.
        """
        u = np.asarray(proposal, dtype=np.float64).reshape(-1)
        if u.shape != (self.size,):
            raise ValueError(f"command has {u.size} values, the filter was built for {self.size}")
        if q is not None:
            q = np.asarray(q, dtype=np.float64).reshape(-1)
        self.counts["ticks"] += 1
        reason = self._hard_stop(u, q, gripper_dist_dev)
        if reason:
            return self._stop(reason)
        if self.force_watchdog is not None:
            reason, detail = self.force_watchdog.check(force, force_stamps)
            if reason:
                return self._stop(reason, detail)

        result = SafetyResult(command=u)
        clipped = np.clip(u, -self._vmax, self._vmax)
        if np.any(clipped != u):
            self.counts["velocity_clipped"] += 1
            result.notes.append("velocity_clipped")
        limited = self._change_limit(clipped, result)
        if limited is None:
            return self._stop("refusal_streak")
        if q is not None and self._qmin is not None:
            limited = self._slow_near_limits(limited, q, result)
        self.last_sent = limited.copy()
        result.command = limited
        return result
