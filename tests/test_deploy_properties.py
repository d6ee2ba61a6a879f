"""Property tests: whatever the policy outputs, no command sent exceeds the limits; interpolation is exact."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sb3_aen.deploy import ControlLoop, Interpolator, KinematicBackend, LoopConfig, SafetyFilter, SafetyLimits
from sb3_aen.deploy.controller import lift_layout
from sb3_aen.deploy.safety import DELTA_TOL

Q0 = [-0.337, -1.430, 2.397, -2.538, -1.571, -0.337]
TOL = 1e-12

# Anything a broken network can emit: NaN, infinities, huge values, denormals, exact bounds.
wild = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.sampled_from([0.04, -0.04, 1e30, -1e30, 5e-324, 0.0]),
    st.floats(-0.1, 0.1),
)
actions = st.lists(st.lists(wild, min_size=6, max_size=6), min_size=1, max_size=12)


def alternating(n: int, amplitude: float) -> list[list[float]]:
    return [[amplitude * (-1) ** k] * 6 for k in range(n)]


limits_st = st.builds(
    SafetyLimits,
    max_velocity=st.floats(0.005, 0.5),
    max_delta=st.floats(0.001, 0.2),
    delta_mode=st.sampled_from(["hold", "ramp"]),
    max_refusal_streak=st.integers(1, 30),
    gripper_delta=st.none(),
)


class RecordingBackend(KinematicBackend):
    """Records (state before, command) for every send and the stops in between."""

    def __init__(self):
        super().__init__({"left": Q0, "right": Q0}, virtual_time=True)
        self.events: list[tuple[str, np.ndarray | None, np.ndarray | None]] = []
        self.layout = lift_layout()

    def send_joint_velocities(self, qd):
        q = self.layout.gather(self.q)
        self.events.append(("send", np.r_[qd["left"][[1, 2, 3]], qd["right"][[1, 2, 3]]], q))
        # Joints the policy does not command must stay still.
        assert all(np.all(v[[0, 4, 5]] == 0) for v in qd.values())
        super().send_joint_velocities(qd)

    def stop(self):
        self.events.append(("stop", None, None))
        super().stop()


def run_loop(outputs, limits, interpolate=True, q_bounds=None):
    backend = RecordingBackend()
    if q_bounds is not None:
        q = backend.layout.gather(backend.q)
        limits = SafetyLimits(**{**limits.__dict__, "q_min": q - q_bounds, "q_max": q + q_bounds})
    it = iter(outputs)
    last = [np.zeros(6)]

    def policy(_signals):
        last[0] = np.asarray(next(it, last[0]), dtype=np.float64)
        return last[0]

    layout = backend.layout
    loop = ControlLoop(backend, policy, layout, Interpolator(6, 4, 20, interpolate=interpolate),
                       SafetyFilter(6, limits, 20), LoopConfig(), log=None)
    report = loop.run(max_ticks=5 * len(outputs) + 5)
    return backend, report, limits


def assert_every_command_within_limits(backend, limits):
    vmax = np.broadcast_to(limits.max_velocity, (6,))
    dmax = np.broadcast_to(limits.max_delta, (6,))
    prev = np.zeros(6)  # the robot starts at rest
    for kind, u, q in backend.events:
        if kind == "stop":
            prev = np.zeros(6)  # after a stop the arm is at rest again
            continue
        assert np.all(np.isfinite(u)), u
        assert np.all(np.abs(u) <= vmax + TOL), (u, vmax)
        assert np.all(np.abs(u - prev) <= dmax + DELTA_TOL + TOL), (u, prev, dmax)
        if limits.q_min is not None:
            # Nothing is ever sent while a joint is outside its position limits.
            assert np.all(q >= limits.q_min) and np.all(q <= limits.q_max), q
        prev = u


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(outputs=actions, limits=limits_st, interpolate=st.booleans())
def test_no_command_sent_exceeds_the_limits_whatever_the_policy_outputs(outputs, limits, interpolate):
    backend, report, limits = run_loop(outputs, limits, interpolate)
    assert_every_command_within_limits(backend, limits)
    bad = [i for i, a in enumerate(outputs) if not np.all(np.isfinite(a))]
    if bad and report.policy_calls > bad[0]:
        # The loop reached the first non-finite output (no earlier safety stop): it must stop right there.
        assert report.safe_stopped and report.end_reason == "policy_nonfinite" and report.policy_calls == bad[0] + 1


@settings(max_examples=60, deadline=None)
@given(n=st.integers(2, 12), amplitude=st.sampled_from([0.04, 1.0, 1e6, 1e38]), limits=limits_st,
       interpolate=st.booleans())
def test_alternating_signs_never_get_through_unfiltered(n, amplitude, limits, interpolate):
    backend, _report, limits = run_loop(alternating(n, amplitude), limits, interpolate)
    assert_every_command_within_limits(backend, limits)


@settings(max_examples=60, deadline=None)
@given(outputs=actions, limits=limits_st, q_bounds=st.floats(0.001, 0.05))
def test_position_limits_hold_whatever_the_policy_outputs(outputs, limits, q_bounds):
    backend, _report, limits = run_loop(outputs, limits, q_bounds=q_bounds)
    assert_every_command_within_limits(backend, limits)


finite_actions = st.lists(st.lists(st.floats(-0.04, 0.04), min_size=3, max_size=3), min_size=1, max_size=10)


@settings(max_examples=200, deadline=None)
@given(seq=finite_actions, ratio=st.sampled_from([1, 2, 4, 5, 10]))
def test_interpolation_is_linear_from_the_previous_action(seq, ratio):
    it = Interpolator(3, 4.0, 4.0 * ratio)
    prev = np.zeros(3)
    for a in map(np.asarray, seq):
        assert it.needs_action
        it.push(a)
        cmds = np.array([it.step() for _ in range(ratio)])
        expected = prev + np.outer(np.arange(1, ratio + 1) / ratio, a - prev)
        np.testing.assert_allclose(cmds, expected, rtol=0, atol=1e-15)
        np.testing.assert_allclose(cmds[-1], a, rtol=0, atol=1e-15)  # the action itself ends each period
        lo, hi = np.minimum(prev, a), np.maximum(prev, a)
        assert np.all(cmds >= lo - 1e-15) and np.all(cmds <= hi + 1e-15)  # never overshoots
        steps = np.abs(np.diff(np.vstack([prev, cmds]), axis=0))
        assert np.all(steps <= np.abs(a - prev) / ratio + 1e-15)
        prev = a


@settings(max_examples=100, deadline=None)
@given(seq=st.lists(st.lists(st.floats(-0.04, 0.04), min_size=6, max_size=6), min_size=1, max_size=10))
def test_interpolated_bounded_policy_passes_default_limits_untouched(seq):
    """With 4 -> 20 Hz interpolation, no command of a +-0.04 policy is refused or altered by the defaults."""
    limits = SafetyLimits(gripper_delta=None)
    backend, report, _ = run_loop(seq, limits)
    assert report.safety_counts.get("delta_refused", 0) == 0 and not report.safe_stopped
    it = Interpolator(6, 4, 20)
    expected = []
    for a in seq:
        it.push(np.asarray(a))
        expected += [it.step() for _ in range(5)]
    sent = [u for kind, u, _ in backend.events if kind == "send"][: len(expected)]
    np.testing.assert_allclose(sent, expected, rtol=0, atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(proposals=st.lists(st.lists(wild, min_size=2, max_size=2), min_size=1, max_size=20), limits=limits_st)
def test_filter_output_invariants_and_safe_commands_pass_unchanged(proposals, limits):
    f = SafetyFilter(2, limits)
    prev = np.zeros(2)
    for p in map(np.asarray, proposals):
        r = f.filter(p)
        if r.stop:
            assert np.all(r.command == 0)
            prev = np.zeros(2)
            continue
        assert np.all(np.isfinite(r.command))
        assert np.all(np.abs(r.command) <= limits.max_velocity + TOL)
        assert np.all(np.abs(r.command - prev) <= limits.max_delta + DELTA_TOL + TOL)
        if np.all(np.abs(p) <= limits.max_velocity) and np.all(np.abs(p - prev) <= limits.max_delta):
            np.testing.assert_array_equal(r.command, p)  # a safe command is sent as it is
            assert not r.refused
        prev = r.command
