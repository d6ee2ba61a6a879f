"""The standalone controller: interpolator, safety filter, loop, backends, run log, CLI."""

from __future__ import annotations

import csv
import itertools
import math

import numpy as np
import pytest

from sb3_aen.deploy import (
    CommandLayout,
    ControlLoop,
    Interpolator,
    KinematicBackend,
    LoopConfig,
    RobotState,
    RunLog,
    SafetyFilter,
    SafetyLimits,
    URBackend,
    plot_runs,
    tick_ratio,
)
from sb3_aen.deploy.controller import lift_layout
from sb3_aen.deploy.manifest import UR_JOINTS
from sb3_aen.deploy.robots import RobotBackend

Q0 = [-0.337, -1.430, 2.397, -2.538, -1.571, -0.337]  # the lift's grasp pose


# -- interpolator ------------------------------------------------------------------------------------
@pytest.mark.parametrize("policy, control, ratio", [(4, 20, 5), (4, 4, 1), (5, 20, 4), (0.5, 20, 40), (4.0, 100.0, 25)])
def test_tick_ratio_accepts_dividing_rates(policy, control, ratio):
    assert tick_ratio(policy, control) == ratio


@pytest.mark.parametrize("policy, control", [(6, 20), (4, 10), (20, 4), (0, 20), (-4, 20), (4, math.inf), (math.nan, 20)])
def test_tick_ratio_rejects_rates_that_do_not_divide(policy, control):
    with pytest.raises(ValueError, match=r"multiple|positive"):
        tick_ratio(policy, control)


def test_interpolation_reaches_each_action_in_five_linear_steps():
    it = Interpolator(2, 4, 20)
    assert it.needs_action
    it.push(np.array([0.04, -0.02]))
    got = [it.step() for _ in range(5)]
    np.testing.assert_allclose(got, [[0.008 * k, -0.004 * k] for k in range(1, 6)])
    assert it.needs_action
    it.push(np.array([0.0, 0.0]))
    got = [it.step() for _ in range(5)]
    np.testing.assert_allclose(got, [[0.04 - 0.008 * k, -0.02 + 0.004 * k] for k in range(1, 6)], atol=1e-15)


def test_zero_order_hold_jumps_and_holds():
    it = Interpolator(1, 4, 20, interpolate=False)
    it.push(np.array([0.03]))
    assert [float(it.step()[0]) for _ in range(5)] == [0.03] * 5


def test_late_action_holds_the_target():
    it = Interpolator(1, 4, 20)
    it.push(np.array([0.01]))
    for _ in range(5):
        it.step()
    assert float(it.step()[0]) == 0.01  # no new action: keep the period's end value, never extrapolate


def test_interpolator_rejects_wrong_shape():
    with pytest.raises(ValueError, match="expected 3 values"):
        Interpolator(3).push(np.zeros(2))


# -- safety filter -----------------------------------------------------------------------------------
def test_velocity_is_clipped_and_counted():
    f = SafetyFilter(2, SafetyLimits(max_velocity=0.04, max_delta=1.0))
    r = f.filter(np.array([0.5, -0.01]))
    np.testing.assert_allclose(r.command, [0.04, -0.01])
    assert f.counts["velocity_clipped"] == 1 and not r.refused


def test_hold_refuses_a_jump_and_resends_the_last_command():
    f = SafetyFilter(1, SafetyLimits(max_delta=0.01, delta_mode="hold"))
    f.filter(np.array([0.005]))
    r = f.filter(np.array([0.03]))
    assert r.refused and r.reason == "delta" and r.command[0] == 0.005
    assert f.counts["delta_refused"] == 1
    r = f.filter(np.array([0.012]))  # within 0.01 of the last *sent* command again: accepted
    assert not r.refused and r.command[0] == 0.012


def test_ramp_moves_toward_the_proposal_by_max_delta():
    f = SafetyFilter(2, SafetyLimits(max_delta=0.01, delta_mode="ramp"))
    r = f.filter(np.array([0.035, -0.002]))
    np.testing.assert_allclose(r.command, [0.01, -0.002])
    r = f.filter(np.array([0.035, -0.002]))
    np.testing.assert_allclose(r.command, [0.02, -0.002])
    assert f.counts["delta_refused"] == 2


def test_refusal_streak_stops_the_robot():
    f = SafetyFilter(1, SafetyLimits(max_delta=0.01, max_refusal_streak=3))
    results = [f.filter(np.array([0.04])) for _ in range(4)]
    assert [r.stop for r in results] == [False, False, False, True]
    assert results[-1].reason == "refusal_streak" and np.all(results[-1].command == 0)


def test_off_mode_only_counts():
    f = SafetyFilter(1, SafetyLimits(max_delta=0.01, delta_mode="off"))
    r = f.filter(np.array([0.04]))
    assert r.command[0] == 0.04 and not r.refused and f.counts["delta_exceeded"] == 1


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_command_stops(bad):
    f = SafetyFilter(2)
    r = f.filter(np.array([0.01, bad]))
    assert r.stop and r.reason == "nonfinite" and np.all(r.command == 0)


def test_gripper_margin_stops():
    f = SafetyFilter(1, SafetyLimits(gripper_delta=0.01))
    assert not f.filter(np.array([0.0]), gripper_dist_dev=0.009).stop
    r = f.filter(np.array([0.0]), gripper_dist_dev=0.011)
    assert r.stop and r.reason == "gripper_margin"
    assert f.filter(np.array([0.0]), gripper_dist_dev=math.nan).stop


def test_position_limits_decelerate_near_and_stop_beyond():
    f = SafetyFilter(1, SafetyLimits(max_delta=0.01, q_min=np.array([-1.0]), q_max=np.array([1.0])), control_rate_hz=20)
    for u in (0.01, 0.02, 0.03, 0.04):
        f.filter(np.array([u]), q=np.array([0.0]))
    assert f.last_sent[0] == 0.04
    r = f.filter(np.array([0.04]), q=np.array([0.999]))  # 0.999 + 0.04 * 0.05 > 1: would cross
    assert r.command[0] == pytest.approx(0.03) and f.counts["position_limited"] == 1
    r = f.filter(np.array([-0.04]), q=np.array([0.999]))  # moving away from the limit is allowed
    assert r.command[0] == pytest.approx(0.02)
    assert f.filter(np.array([0.0]), q=np.array([1.01])).reason == "position_limit"


def test_limits_validate():
    with pytest.raises(ValueError, match="delta_mode"):
        SafetyLimits(delta_mode="clip")
    with pytest.raises(ValueError, match="max_delta"):
        SafetyLimits(max_delta=0)
    with pytest.raises(ValueError, match="both q_min and q_max"):
        SafetyLimits(q_min=np.zeros(1))


# -- loop --------------------------------------------------------------------------------------------
def _loop(policy, backend=None, limits=None, **cfg):
    backend = backend or KinematicBackend({"left": Q0, "right": Q0}, virtual_time=True)
    layout = lift_layout()
    loop = ControlLoop(backend, policy, layout, Interpolator(6, 4, 20), SafetyFilter(6, limits or SafetyLimits(), 20),
                       LoopConfig(**cfg), log=RunLog(layout.slot_names()))
    return loop, backend


def test_loop_calls_policy_every_fifth_tick_and_sends_interpolated_commands():
    calls = []

    def policy(signals):
        calls.append(signals["left.q"].copy())
        return np.full(6, 0.02 * (-1) ** len(calls))

    loop, backend = _loop(policy)
    rep = loop.run(max_ticks=20)
    assert rep.ticks == 20 and rep.policy_calls == 4 and rep.end_reason == "max_ticks" and not rep.safe_stopped
    sent = np.array([s["left"][1] for s in backend.sent])
    np.testing.assert_allclose(sent[:5], [-0.004, -0.008, -0.012, -0.016, -0.02])
    np.testing.assert_allclose(sent[5:10], -0.02 + 0.008 * np.arange(1, 6))
    # Held joints get zero velocity; only shoulder_lift, elbow, wrist_1 move.
    assert all(np.all(s["left"][[0, 4, 5]] == 0) for s in backend.sent)
    # The policy saw the arm move between its calls.
    assert not np.allclose(calls[0], calls[1])
    assert backend.stops == 1  # a normal end also leaves the arm at rest


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nonfinite_policy_output_safe_stops(bad):
    n = itertools.count()
    loop, backend = _loop(lambda s: np.full(6, bad if next(n) == 2 else 0.01))
    rep = loop.run(max_ticks=50)
    assert rep.safe_stopped and rep.end_reason == "policy_nonfinite" and backend.stops == 1
    assert rep.ticks == 10 and all(np.all(np.isfinite(v)) for s in backend.sent for v in s.values())


class FrozenClockBackend(KinematicBackend):
    """The robot stops reporting new states after ``freeze_after`` reads."""

    def __init__(self, freeze_after):
        super().__init__({"left": Q0, "right": Q0}, virtual_time=True)
        self.freeze_after, self.reads = freeze_after, 0

    def read_state(self):
        self.reads += 1
        s = super().read_state()
        if self.reads > self.freeze_after:
            s.timestamp = self.freeze_after
        return s


def test_stale_state_safe_stops():
    loop, backend = _loop(lambda s: np.zeros(6), backend=FrozenClockBackend(5), max_state_age_s=0.12)
    rep = loop.run(max_ticks=100)
    assert rep.safe_stopped and rep.end_reason.startswith("stale_state") and backend.stops == 1
    assert rep.ticks == 8  # the reading of tick 5 is accepted for 0.12 s = two more ticks


def test_robot_not_ok_safe_stops():
    class Protective(KinematicBackend):
        def read_state(self):
            s = super().read_state()
            if len(self.sent) == 3:
                s.ok, s.reason = False, "left: ProtectiveStopped"
            return s

    loop, backend = _loop(lambda s: np.zeros(6), backend=Protective({"left": Q0, "right": Q0}, virtual_time=True))
    rep = loop.run(max_ticks=10)
    assert rep.end_reason == "robot_not_ok: left: ProtectiveStopped" and backend.stops == 1


def test_exception_in_policy_stops_then_propagates():
    def policy(signals):
        raise RuntimeError("boom")

    loop, backend = _loop(policy)
    with pytest.raises(RuntimeError, match="boom"):
        loop.run(max_ticks=10)
    assert backend.stops == 1 and loop.report.end_reason == "exception: RuntimeError: boom"


def test_keyboard_interrupt_stops_the_robot():
    class Interrupting(KinematicBackend):
        def send_joint_velocities(self, qd):
            super().send_joint_velocities(qd)
            if len(self.sent) == 7:
                raise KeyboardInterrupt

    loop, backend = _loop(lambda s: np.zeros(6), backend=Interrupting({"left": Q0, "right": Q0}, virtual_time=True))
    with pytest.raises(KeyboardInterrupt):
        loop.run()
    assert backend.stops == 1 and loop.report.safe_stopped


class FakeClock:
    """Manual monotonic clock: sleeping advances it; ``slow`` ticks take ``cost`` seconds of compute."""

    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t

    def sleep(self, s):
        self.t += s


def test_deadline_miss_accounting_and_streak_stop():
    clock = FakeClock()
    costs = iter([0.01, 0.07, 0.01, 0.01, 0.07, 0.07, 0.07, 0.01])

    class Slow(KinematicBackend):
        def send_joint_velocities(self, qd):
            super().send_joint_velocities(qd)
            clock.t += next(costs)

    backend = Slow({"left": Q0, "right": Q0})
    layout = lift_layout()
    loop = ControlLoop(backend, lambda s: np.zeros(6), layout, Interpolator(6, 4, 20), SafetyFilter(6), LoopConfig(),
                       clock=clock, sleep=clock.sleep)
    rep = loop.run(max_ticks=20)
    assert rep.deadline_misses == 4 and rep.max_deadline_streak == 3
    assert rep.end_reason.startswith("deadline_streak") and backend.stops == 1
    # After the late tick 1 (ends at +0.08) the loop resumes on the grid at +0.10, not at +0.08 + 0.05.
    assert rep.jitter_s[:3] == pytest.approx([0.0, 0.0, 0.0])


def test_loop_rejects_mismatched_parts():
    with pytest.raises(ValueError, match="sizes disagree"):
        ControlLoop(KinematicBackend({"left": Q0}), lambda s: np.zeros(3), lift_layout(), Interpolator(3), SafetyFilter(3))


# -- UR backend against a fake ur_rtde -------------------------------------------------------------
class FakeRTDE:
    """Records calls with ur_rtde's method names; integrates speedJ so the state moves."""

    def __init__(self, host, log):
        self.host, self.log, self.q, self.qd, self.t = host, log, np.array(Q0), np.zeros(6), 0.0
        self.protective = False

    # RTDEReceiveInterface
    def getActualQ(self):
        self.log.append((self.host, "getActualQ"))
        return list(self.q)

    def getTimestamp(self):
        return self.t

    def isConnected(self):
        return True

    def isProtectiveStopped(self):
        return self.protective

    def getActualTCPPose(self):
        return [0.5 + 0.01 * self.q[1], 0.0, 0.3, 0, 0, 0]

    # RTDEControlInterface
    def speedJ(self, qd, acceleration=0.5, time=0.0):
        self.log.append((self.host, "speedJ", list(qd), acceleration, time))
        self.q = self.q + np.asarray(qd) * 0.05
        self.t += 0.05

    def speedStop(self, a=10.0):
        self.log.append((self.host, "speedStop", a))

    def stopScript(self):
        self.log.append((self.host, "stopScript"))

    def disconnect(self):
        self.log.append((self.host, "disconnect"))


@pytest.fixture
def fake_ur():
    calls = []
    arms = {}

    def factory(host):
        arms.setdefault(host, FakeRTDE(host, calls))
        return arms[host]

    backend = URBackend({"left": "10.0.0.1", "right": "10.0.0.2"}, acceleration=0.4, stop_deceleration=1.5,
                        control_factory=factory, receive_factory=factory,
                        base_in_world={"left": np.eye(4), "right": np.diag([-1.0, -1.0, 1.0, 1.0])})
    return backend, calls, arms


def test_ur_backend_maps_to_speedj_and_speedstop(fake_ur):
    backend, calls, _arms = fake_ur
    clock = FakeClock()
    layout = lift_layout()
    loop = ControlLoop(backend, lambda s: np.full(6, 0.01), layout, Interpolator(6, 4, 20), SafetyFilter(6), LoopConfig(),
                       clock=clock, sleep=clock.sleep)
    rep = loop.run(max_ticks=10)
    assert rep.ticks == 10 and not rep.safe_stopped
    speedj = [c for c in calls if c[1] == "speedJ" and c[0] == "10.0.0.1"]
    assert len(speedj) == 10
    _host, _, qd, acc, t = speedj[-1]
    assert qd == pytest.approx([0, 0.01, 0.01, 0.01, 0, 0]) and acc == 0.4 and t == 0.0
    assert ("10.0.0.1", "speedStop", 1.5) in calls and ("10.0.0.2", "speedStop", 1.5) in calls
    backend.close()
    assert ("10.0.0.1", "stopScript") in calls


def test_ur_backend_reports_protective_stop_and_gripper_distance(fake_ur):
    backend, _calls, arms = fake_ur
    s = backend.read_state()
    assert s.ok and s.extras["gripper_dist_dev"] == 0.0 and s.q["left"].shape == (6,)
    arms["10.0.0.1"].q[1] += 0.5  # left TCP moves 5 mm: the distance changes
    assert backend.read_state().extras["gripper_dist_dev"] == pytest.approx(0.005)
    arms["10.0.0.2"].protective = True
    s = backend.read_state()
    assert not s.ok and "ProtectiveStopped" in s.reason


def test_ur_backend_refuses_nonfinite_velocities(fake_ur):
    backend, calls, _ = fake_ur
    with pytest.raises(ValueError, match="6 finite joint velocities"):
        backend.send_joint_velocities({"left": [0, np.nan, 0, 0, 0, 0], "right": [0] * 6})
    assert not any(c[1] == "speedJ" for c in calls)


def test_ur_backend_without_ur_rtde_says_how_to_install(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_rtde(name, *a, **k):
        if name.startswith("rtde_"):
            raise ImportError(name)
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_rtde)
    with pytest.raises(ImportError, match=r"sb3-aen\[robot\]"):
        URBackend({"left": "10.0.0.1"})


# -- run log -----------------------------------------------------------------------------------------
def test_run_log_csv_and_plot(tmp_path):
    loop, _ = _loop(lambda s: np.full(6, 0.02))
    loop.run(max_ticks=15)
    path = loop.log.write_csv(tmp_path / "run.csv")
    with open(path) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 15
    assert float(rows[4]["cmd.left.elbow"]) == pytest.approx(0.02) and rows[0]["policy_step"] == "1"
    assert {"q.right.wrist_1", "pot_height", "refused"} <= set(rows[0])
    png = plot_runs({"a": loop.log}, tmp_path / "plot.png")
    assert png.stat().st_size > 10_000
    assert loop.log.smoothness()["max_step"] == pytest.approx(0.004)


def test_command_layout_round_trip():
    layout = lift_layout()
    assert layout.size == 6
    v = layout.to_arm_velocities(np.arange(6.0))
    np.testing.assert_array_equal(v["left"], [0, 0, 1, 2, 0, 0])
    np.testing.assert_array_equal(v["right"], [0, 3, 4, 5, 0, 0])
    q = {"left": np.arange(6.0), "right": 10 + np.arange(6.0)}
    np.testing.assert_array_equal(layout.gather(q), [1, 2, 3, 11, 12, 13])
    assert CommandLayout(arms={"a": UR_JOINTS}, slots=(("a", 0),)).slot_names() == ["a.shoulder_pan"]


def test_robot_backend_is_abstract():
    with pytest.raises(TypeError):
        RobotBackend()  # type: ignore[abstract]
    s = RobotState(timestamp=0.0, q={"left": np.zeros(6)}, extras={"pot_height": 1.0})
    assert set(s.signals()) == {"left.q", "pot_height"}
