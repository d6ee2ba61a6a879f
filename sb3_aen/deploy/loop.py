"""The fixed-rate control loop: read state, (every ``ratio`` ticks) ask the policy, interpolate, filter, send.

Timing runs on a monotonic clock. Tick ``k`` is scheduled at ``t0 + k * period``; the loop sleeps until
then, and records the *jitter* (how late it woke) and the *compute time* (read + policy + interpolation
+ safety + send). A tick that ends after its deadline is a *deadline miss*; the next tick is then
scheduled at the next slot on the original grid (late ticks are skipped, never bunched up), and
``max_deadline_streak`` consecutive misses stop the robot.

Safe stop (``backend.stop()``: zero velocity, ``speedStop`` on a UR) happens on:

- a stale state: an arm's timestamp (``RobotState.arm_stamps``, each judged against that arm's newest earlier
  one, since two robot controllers keep two clocks; else the state's ``timestamp``) has not risen above every
  earlier stamp for ``max_state_age_s`` (a stamp that alternates or runs backwards is no new reading) or is not
  finite (a NaN timestamp never "advances"), or the backend reports itself
  not ok (disconnected, protective stop, an empty ``getActualQ``), or the joint angles are missing, of
  the wrong size or NaN/inf;
- a measured joint outside the arm's joint limits (``joint_limits``: the manifest's, else the
  backend's), checked on every joint of every arm, commanded or not;
- a non-finite policy output, or one of another width than the manifest says (checked on every call);
- a stop requested by the safety filter (gripper margin, force limit, joint limit, refusal streak,
  non-finite command);
- the missed-deadline streak;
- any exception, including ``KeyboardInterrupt``: the robot is stopped first, then the exception
  propagates (the report is kept in :attr:`ControlLoop.report`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sb3_aen.deploy.interpolator import Interpolator
from sb3_aen.deploy.policy import CommandLayout, PolicyOutputError
from sb3_aen.deploy.robots import RobotBackend, RobotState
from sb3_aen.deploy.runlog import RunLog
from sb3_aen.deploy.safety import SafetyFilter

Policy = Callable[[Mapping[str, Any]], np.ndarray]


@dataclass(frozen=True)
class LoopConfig:
    """Timing and stop rules of :class:`ControlLoop`.

    :param control_rate_hz: tick rate (20 Hz in the paper).
    :param max_state_age_s: the state is stale when its timestamp has not risen above every earlier one for this
        long.
    :param max_deadline_streak: this many consecutive missed deadlines stop the robot.
    :param realtime: pace ticks on the wall clock. ``None``: real time unless the backend has its own
        clock (a simulator), which then sets the pace.
    """

    control_rate_hz: float = 20.0
    max_state_age_s: float = 0.15
    max_deadline_streak: int = 3
    realtime: bool | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.control_rate_hz) and self.control_rate_hz > 0):
            raise ValueError(f"control_rate_hz must be positive, got {self.control_rate_hz!r}")
        if not self.max_state_age_s > 0:
            raise ValueError(f"max_state_age_s must be positive, got {self.max_state_age_s!r}")
        if self.max_deadline_streak < 1:
            raise ValueError(f"max_deadline_streak must be at least 1, got {self.max_deadline_streak!r}")


def percentiles(values: np.ndarray) -> dict[str, float]:
    """p50 / p99 / max of a sample (NaN for an empty one)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)), "max": float(v.max())}


@dataclass
class LoopReport:
    """What happened in one run.

    :param ticks: control ticks completed (commands sent).
    :param policy_calls: policy inferences.
    :param end_reason: ``"done"`` (episode over), ``"max_ticks"``, or the safe-stop reason.
    :param safe_stopped: the run ended by a safe stop.
    :param deadline_misses: ticks that ended after their deadline.
    :param safety_counts: the safety filter's counters (``delta_refused``, ``velocity_clipped``...).
    """

    ticks: int = 0
    policy_calls: int = 0
    end_reason: str = ""
    safe_stopped: bool = False
    deadline_misses: int = 0
    max_deadline_streak: int = 0
    jitter_s: list[float] = field(default_factory=list)
    compute_s: list[float] = field(default_factory=list)
    policy_s: list[float] = field(default_factory=list)
    interp_s: list[float] = field(default_factory=list)
    safety_s: list[float] = field(default_factory=list)
    safety_counts: dict[str, int] = field(default_factory=dict)
    force_peak_n: dict[str, float] = field(default_factory=dict)

    def timing_table(self) -> dict[str, dict[str, float]]:
        """Seconds, p50/p99/max, for each measured part of a tick."""
        return {name: percentiles(np.asarray(getattr(self, f"{name}_s"))) for name in
                ("policy", "interp", "safety", "compute", "jitter")}

    def summary(self) -> dict[str, Any]:
        return {
            "ticks": self.ticks, "policy_calls": self.policy_calls, "end_reason": self.end_reason,
            "safe_stopped": self.safe_stopped, "deadline_misses": self.deadline_misses,
            "max_deadline_streak": self.max_deadline_streak, "safety_counts": dict(self.safety_counts),
            "force_peak_n": dict(self.force_peak_n), "timing_s": self.timing_table(),
        }


class SafeStop(Exception):
    """Internal: unwinds a tick after the robot was stopped."""


class ControlLoop:
    """Drive ``backend`` with ``policy`` at a fixed rate, through the interpolator and the safety filter.

    :param backend: the robot(s).
    :param policy: ``signals -> flat action`` (a :class:`~sb3_aen.deploy.policy.TeamPolicy`, or any callable
        taking the :meth:`~sb3_aen.deploy.robots.RobotState.signals` dict).
    :param layout: where each entry of the flat action goes.
    :param interpolator: spreads each action over ``ratio`` ticks.
    :param safety: the filter every command passes.
    :param config: timing and stop rules.
    :param log: optional run log, filled per tick.
    :param clock: monotonic clock override (seconds); default the backend's clock or ``time.monotonic``.
    :param sleep: sleep override, for tests.
    :param joint_limits: arm name -> (lower, upper) joint-position limits (rad), checked against every
        measured joint each tick; default ``backend.joint_limits`` (``None``: not checked).
    """

    def __init__(
        self,
        backend: RobotBackend,
        policy: Policy,
        layout: CommandLayout,
        interpolator: Interpolator,
        safety: SafetyFilter,
        config: LoopConfig | None = None,
        log: RunLog | None = None,
        clock: Callable[[], float] | None = None,
        sleep: Callable[[float], None] | None = None,
        joint_limits: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
    ) -> None:
        self.config = config or LoopConfig()
        if interpolator.size != layout.size or safety.size != layout.size:
            raise ValueError(
                f"sizes disagree: layout {layout.size}, interpolator {interpolator.size}, safety filter {safety.size}")
        if abs(interpolator.control_rate_hz - self.config.control_rate_hz) > 1e-9:
            raise ValueError(f"interpolator runs at {interpolator.control_rate_hz} Hz, the loop at "
                             f"{self.config.control_rate_hz} Hz")
        self.backend, self.policy, self.layout = backend, policy, layout
        self.interpolator, self.safety, self.log = interpolator, safety, log
        realtime = self.config.realtime
        if realtime is None:
            realtime = backend.clock is None
        if clock is not None:
            self.clock = clock
        elif realtime or backend.clock is None:
            self.clock = time.monotonic
        else:
            self.clock = backend.clock
        # Simulated time advances when the backend steps; sleeping would only waste wall time.
        self.sleep = sleep or (time.sleep if realtime else (lambda _s: None))
        self.period = 1.0 / self.config.control_rate_hz
        if safety.force_watchdog is not None:
            # The arms that must report a force are the cell's, known now: not those of the first reading, which
            # would never require an arm whose sensor was silent from the start.
            safety.force_watchdog.require(tuple(backend.arms))
        self.report = LoopReport()
        limits = joint_limits if joint_limits is not None else getattr(backend, "joint_limits", None)
        self.joint_limits: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for arm, (lo, hi) in (limits or {}).items():
            if arm not in backend.arms:
                continue  # limits of an arm this backend does not drive
            lo_a = np.broadcast_to(np.asarray(lo, dtype=np.float64), (len(backend.arms[arm]),)).copy()
            hi_a = np.broadcast_to(np.asarray(hi, dtype=np.float64), (len(backend.arms[arm]),)).copy()
            if not np.all(lo_a < hi_a):
                raise ValueError(f"arm '{arm}': joint limits need lower < upper, got {lo_a} and {hi_a}")
            self.joint_limits[arm] = (lo_a, hi_a)

    def _safe_stop(self, reason: str) -> None:
        self.report.safe_stopped = True
        self.report.end_reason = reason
        try:
            self.backend.stop()
        finally:
            self.safety.notify_stopped()
            self.interpolator.reset()
            if self.log is not None:
                self.log.event(self.clock(), self.report.ticks, "safe_stop", reason)

    def _check_state(self, state: RobotState, now: float) -> None:
        """Raise :class:`SafeStop` if the reading must not be acted on."""
        if not state.ok:
            raise SafeStop(f"robot_not_ok: {state.reason}")
        if state.arm_stamps:
            for arm, stamp in state.arm_stamps.items():
                self._check_stamp(stamp, now, arm)
        else:
            self._check_stamp(state.timestamp, now)
        for arm, joints in self.backend.arms.items():
            q = state.q.get(arm)
            if q is None or np.shape(q) != (len(joints),):
                got = "nothing" if q is None else f"{np.size(q)} values"
                raise SafeStop(f"bad_state: arm '{arm}' reported {got} for its {len(joints)} joint angles")
        if not all(np.all(np.isfinite(q)) for q in state.q.values()):
            raise SafeStop("nonfinite_state")
        self._check_joint_limits(state)

    def _check_stamp(self, stamp: float, now: float, arm: str = "") -> None:
        """Stop unless ``stamp`` (of ``arm``'s reading, or of the whole state) rose above the newest one seen
        within ``max_state_age_s``."""
        which = f"arm '{arm}': " if arm else ""
        try:
            finite = math.isfinite(float(stamp))
        except (TypeError, ValueError):
            finite = False
        if not finite:
            # NaN != NaN: compared as usual, a NaN timestamp would look new on every tick forever.
            raise SafeStop(f"stale_state: {which}the state's timestamp is not finite ({stamp!r})")
        last = self._last_stamps.get(arm)
        # Only a stamp newer than every earlier one is a new reading: a frozen reading whose stamp alternates
        # (100, 101, 100...) or runs backwards "changes" on every tick, yet nothing new was measured.
        if last is None or stamp > last[0]:
            self._last_stamps[arm] = (stamp, now)
        elif now - last[1] > self.config.max_state_age_s:
            raise SafeStop(f"stale_state: {which}no new reading for {now - last[1]:.3f} s")

    def _check_joint_limits(self, state: RobotState) -> None:
        for arm, (lo, hi) in self.joint_limits.items():
            q = np.asarray(state.q[arm], dtype=np.float64)
            bad = np.flatnonzero((q < lo) | (q > hi))
            if bad.size:
                j = int(bad[0])
                raise SafeStop(f"joint_limit: {arm}.{self.backend.arms[arm][j]} measured at {q[j]:.4f} rad, "
                               f"outside its limits [{lo[j]:.4f}, {hi[j]:.4f}]")

    def _tick(self, k: int, now: float, t0: float) -> bool:
        """One control tick: read, (maybe) infer, interpolate, filter, send. False when the episode is over."""
        rep, perf = self.report, time.perf_counter
        c0 = perf()
        state = self.backend.read_state()
        if state.done:
            return False
        self._check_state(state, now)
        p0 = perf()
        new_action = None
        if self.interpolator.needs_action:
            try:
                new_action = np.asarray(self.policy(state.signals()), dtype=np.float64)
            except PolicyOutputError as exc:
                raise SafeStop(f"policy_bad_output: {exc}") from None
            if new_action.shape != (self.layout.size,):
                raise SafeStop(f"policy_bad_output: the policy returned {new_action.size} values for the "
                               f"{self.layout.size} commanded joints")
            rep.policy_calls += 1
            if not np.all(np.isfinite(new_action)):
                raise SafeStop("policy_nonfinite")
        p1 = perf()
        if new_action is not None:
            self.interpolator.push(new_action)
        proposal = self.interpolator.step()
        p2 = perf()
        q_cmd = self.layout.gather(state.q)
        result = self.safety.filter(proposal, q=q_cmd, gripper_dist_dev=state.extras.get("gripper_dist_dev"),
                                    force=state.force, force_stamps=state.force_stamps or None)
        p3 = perf()
        if result.stop:
            raise SafeStop(f"safety_{result.reason}" + (f": {result.detail}" if result.detail else ""))
        self.backend.send_joint_velocities(self.layout.to_arm_velocities(result.command))
        rep.ticks += 1
        if new_action is not None:
            rep.policy_s.append(p1 - p0)
        rep.interp_s.append(p2 - p1)
        rep.safety_s.append(p3 - p2)
        rep.compute_s.append(perf() - c0)
        if self.log is not None:
            self.log.record(now - t0, k, result.command, proposal, q_cmd, state.extras,
                            result.refused, result.reason, new_action, force=state.force)
        return True

    def run(self, max_ticks: int | None = None) -> LoopReport:
        """Run until the episode ends, ``max_ticks`` commands were sent, or a safe stop.

        :param max_ticks: stop (normally, with ``backend.stop()``) after this many ticks; ``None`` runs
            until the backend reports ``done`` or a safe stop happens.
        """
        self.report = rep = LoopReport()
        period, clock = self.period, self.clock
        t0 = clock()
        k = streak = 0
        self._last_stamps: dict[str, tuple[float, float]] = {}  # arm ("" = the whole state) -> (stamp, seen at)
        watchdog = self.safety.force_watchdog
        if watchdog is not None:
            watchdog.peak_n.clear()  # this run's peaks
        try:
            rep.end_reason = "max_ticks"
            while max_ticks is None or rep.ticks < max_ticks:
                scheduled = t0 + k * period
                now = clock()
                if now < scheduled:
                    self.sleep(scheduled - now)
                    now = clock()
                rep.jitter_s.append(max(0.0, now - scheduled))
                if not self._tick(k, now, t0):
                    rep.end_reason = "done"
                    break
                k += 1
                end = clock()
                if end > scheduled + period + 1e-9:
                    rep.deadline_misses += 1
                    streak += 1
                    rep.max_deadline_streak = max(rep.max_deadline_streak, streak)
                    if streak >= self.config.max_deadline_streak:
                        raise SafeStop(f"deadline_streak: {streak} ticks late in a row")
                    # Skip to the next slot on the grid rather than run late ticks back to back.
                    k = max(k, math.ceil((end - t0) / period - 1e-9))
                else:
                    streak = 0
            if rep.end_reason == "max_ticks":
                self.backend.stop()
        except SafeStop as stop:
            self._safe_stop(str(stop))
        except BaseException as exc:
            self._safe_stop(f"exception: {type(exc).__name__}: {exc}")
            raise
        finally:
            rep.safety_counts = dict(self.safety.counts)
            rep.force_peak_n = dict(watchdog.peak_n) if watchdog is not None else {}
        return rep
