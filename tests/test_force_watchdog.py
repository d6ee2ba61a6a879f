"""The controller's force watchdog (issue 27, part 3): limit, non-finite, missing and stale readings; the UR
rest-force compensation on fake arms; the manifest's ``force_limit_n``; the simulator's squeeze and replays.

The UR arms are fakes (:class:`tests.test_deploy_ur.FakeUR` with a flange sensor): the only hardware we do not
have. The simulator is real MuJoCo physics.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sb3_aen.deploy import ControlLoop, Interpolator, KinematicBackend, LoopConfig, SafetyFilter, SafetyLimits
from sb3_aen.deploy.cli import main
from sb3_aen.deploy.controller import build_controller, lift_layout
from sb3_aen.deploy.force import ForceCalibrationError, ForceWatchdog, RestForce, validate_force_limit_n
from sb3_aen.deploy.kinematics import ur5e_fk
from sb3_aen.deploy.manifest import Manifest, ManifestError, load_manifest
from tests.test_deploy import FakeClock
from tests.test_deploy_cli import team_export, zips  # noqa: F401 - fixtures: a small exported team
from tests.test_deploy_ur import HOSTS, FakeUR, fake_factory, patch_ur_backend

#: What the fake sensor reads at rest: part of the pot's weight (base frame) and a bias turning with the tool.
WEIGHT = np.array([0.0, 0.0, -8.0])
BIAS_TOOL = np.array([1.5, -0.7, 0.4])


class FakeSensorUR(FakeUR):
    """A fake UR with a flange force sensor: rest force (weight + R(q) bias) plus ``external(self)``."""

    def __init__(self, host, log):
        super().__init__(host, log)
        self.external = lambda arm: np.zeros(3)
        self.qd_reading = np.zeros(6)
        self.force_override = None  # when set, getActualTCPForce returns this
        self.noise_n = 0.0  # spread of the sensor's noise (N): a real flange sensor never repeats a 6-vector exactly
        self._noise = np.random.default_rng(abs(hash(host)) % 2**32)

    def getActualTCPForce(self):
        self.log.append((self.host, "getActualTCPForce"))
        if self.force_override is not None:
            return self.force_override
        f = WEIGHT + ur5e_fk(self.q)[:3, :3] @ BIAS_TOOL + self.external(self)
        torque = np.array([0.1, 0.2, 0.3])
        if self.noise_n:
            f, torque = f + self._noise.normal(0.0, self.noise_n, 3), torque + self._noise.normal(0.0, self.noise_n, 3)
        return [*f.tolist(), *torque.tolist()]

    def getActualQd(self):
        return list(self.qd_reading)


def sensor_factory(arms, calls):
    def factory(host):
        arms.setdefault(host, FakeSensorUR(host, calls))
        return arms[host]

    return factory


def make_sensor_backend(arms=None, calls=None, **kwargs):
    from sb3_aen.deploy import URBackend

    arms = {} if arms is None else arms
    calls = [] if calls is None else calls
    f = sensor_factory(arms, calls)
    return URBackend(HOSTS, control_factory=f, receive_factory=f, force_sensing=True, sleep=lambda s: None,
                     **kwargs), arms, calls


def run_loop(backend, limits, policy=lambda s: np.full(6, 0.01), ticks=60):
    clock = FakeClock()
    loop = ControlLoop(backend, policy, lift_layout(), Interpolator(6, 4, 20), SafetyFilter(6, limits), LoopConfig(),
                       clock=clock, sleep=clock.sleep)
    return loop.run(max_ticks=ticks)


def speedj_count(calls):
    return sum(1 for c in calls if c[1] == "speedJ")


# -- the watchdog alone ---------------------------------------------------------------------------------
def test_watchdog_passes_below_and_stops_above_the_limit_naming_the_arm():
    w = ForceWatchdog(30.0, dt=0.05)
    assert w.check({"left": 10.0, "right": 29.99}) == ("", "")
    reason, detail = w.check({"left": 10.0, "right": 30.5})
    assert reason == "force_limit" and detail == "arm 'right' measured 30.5 N, above the 30 N limit"
    assert w.peak_n == {"left": 10.0, "right": 30.5}


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "12", None])
def test_watchdog_stops_on_a_non_finite_reading(bad):
    w = ForceWatchdog(30.0, dt=0.05)
    reason, detail = w.check({"left": 1.0, "right": bad})
    assert reason == "force_nonfinite" and "arm 'right'" in detail


def test_watchdog_stops_when_an_arm_stops_reporting():
    w = ForceWatchdog(30.0, dt=0.05)
    assert w.check({"left": 1.0, "right": 1.0}) == ("", "")
    assert w.check({"left": 1.0}) == ("force_missing", "no force reading from arm 'right'")
    assert w.check({})[0] == "force_missing" and w.check(None)[0] == "force_missing"


def test_watchdog_stops_on_a_frozen_reading_after_max_age():
    w = ForceWatchdog(30.0, dt=0.05, max_age_s=0.15)
    for k in range(5):
        assert w.check({"left": 5.0}, {"left": 0.05 * k}) == ("", "")
    # the reading's timestamp freezes: 3 ticks of 50 ms is the 0.15 s allowed, the 4th is stale
    for _ in range(3):
        assert w.check({"left": 5.0}, {"left": 0.2}) == ("", "")
    reason, detail = w.check({"left": 5.0}, {"left": 0.2})
    assert reason == "force_stale" and detail == "arm 'left': no new force reading for 0.200 s"
    assert ForceWatchdog(30.0, dt=0.05).check({"left": 5.0}, {"left": math.nan})[0] == "force_stale"


def test_watchdog_stops_on_a_negative_magnitude():
    """Issue 40 item 6: a force magnitude below zero is no reading (a sign error, a broken driver)."""
    reason, detail = ForceWatchdog(30.0, dt=0.05).check({"left": -50.0, "right": 5.0})
    assert reason == "force_invalid" and detail == "arm 'left' reported a force of -50.0 N: a magnitude is never negative"


def test_watchdog_requires_the_arms_it_was_given_not_those_of_the_first_reading():
    """Issue 40 item 6: an arm absent from the first reading used to be never required."""
    w = ForceWatchdog(30.0, dt=0.05, arms=("left", "right"))
    assert w.check({"left": 1.0}) == ("force_missing", "no force reading from arm 'right'")
    assert w.check({"left": 1.0, "right": 1.0}) == ("", "")


def test_the_loop_requires_a_force_from_every_arm_of_the_backend_from_the_first_tick():
    class LeftForceOnly(KinematicBackend):
        measures_force = True

        def read_state(self):
            state = super().read_state()
            state.force, state.force_stamps = {"left": 5.0}, {"left": state.timestamp}
            return state

    backend = LeftForceOnly({"left": np.zeros(6), "right": np.zeros(6)}, virtual_time=True)
    loop, _ = build_controller(lambda s: np.zeros(6), backend, limits=SafetyLimits(force_limit=30.0, gripper_delta=None),
                               layout=lift_layout(), policy_rate_hz=4.0)
    rep = loop.run(max_ticks=40)
    assert rep.safe_stopped and rep.ticks == 0
    assert rep.end_reason == "safety_force_missing: no force reading from arm 'right'"


@pytest.mark.parametrize("reading", [["1.0", "2.0", "3.0", "0", "0", "0"], [b"1", 2.0, 3.0, 0.0, 0.0, 0.0],
                                     [True, 2.0, 3.0, 0.0, 0.0, 0.0]])
def test_a_non_numeric_tcp_force_is_no_reading(reading):
    """Issue 40 item 6: strings from getActualTCPForce used to be read as numbers."""
    backend, arms, calls = make_sensor_backend()
    arms["10.0.0.1"].force_override = reading
    rep = run_loop(backend, SafetyLimits(force_limit=30.0, gripper_delta=None))
    assert rep.safe_stopped and rep.ticks == 0 and rep.end_reason.startswith("safety_force_nonfinite: arm 'left'")
    assert speedj_count(calls) == 0
    arms, calls = {}, []
    f = sensor_factory(arms, calls)
    arms["10.0.0.1"] = FakeSensorUR("10.0.0.1", calls)
    arms["10.0.0.1"].force_override = reading
    from sb3_aen.deploy import URBackend

    with pytest.raises(ForceCalibrationError, match="left: getActualTCPForce gave no usable reading"):
        URBackend(HOSTS, control_factory=f, receive_factory=f, force_sensing=True, sleep=lambda s: None)


@pytest.mark.parametrize("value", [0, -1.0, math.inf, math.nan, True, "30"])
def test_bad_force_limits_are_refused(value):
    with pytest.raises(ValueError, match="force_limit"):
        SafetyLimits(force_limit=value)
    with pytest.raises(ValueError, match="force_limit_n"):
        validate_force_limit_n(value)


def test_a_force_limit_on_a_backend_without_force_is_refused():
    backend = KinematicBackend({"left": np.zeros(6), "right": np.zeros(6)}, virtual_time=True)
    with pytest.raises(ValueError, match="a force limit of 30 N needs a backend that measures force; KinematicBackend"):
        build_controller(lambda s: np.zeros(6), backend, limits=SafetyLimits(force_limit=30.0, gripper_delta=None),
                         layout=lift_layout(), policy_rate_hz=4.0)


# -- the rest-force compensation --------------------------------------------------------------------------
def test_rest_force_removes_weight_and_turning_bias():
    q0 = np.array([0.0, -1.4, 2.4, -2.5, -1.57, -0.3])
    R0 = ur5e_fk(q0)[:3, :3]
    rng = np.random.default_rng(0)
    samples = WEIGHT + R0 @ BIAS_TOOL + rng.normal(0.0, 0.05, (25, 3))
    rest = RestForce.from_samples(samples, R0)
    assert np.linalg.norm(rest.external(WEIGHT + R0 @ BIAS_TOOL, R0)) < 0.05
    assert 0.0 < rest.noise_n < 0.2
    # the tool turns by a few degrees (the lift's tilt): the bias turns with it and is still removed, and an
    # external squeeze of 12 N along y is recovered
    q1 = q0 + np.array([0.0, 0.05, -0.08, 0.04, 0.0, 0.0])
    R1 = ur5e_fk(q1)[:3, :3]
    external = rest.external(WEIGHT + R1 @ BIAS_TOOL + np.array([0.0, 12.0, 0.0]), R1)
    assert np.allclose(external, [0.0, 12.0, 0.0], atol=0.1)
    with pytest.raises(ValueError, match="rest force samples"):
        RestForce.from_samples([[1.0, np.nan, 0.0]], R0)


def test_ur_backend_calibrates_at_rest_and_reports_the_force_beyond_holding():
    backend, arms, calls = make_sensor_backend()
    assert sum(1 for c in calls if c[1] == "getActualTCPForce") == 2 * 25  # 25 rest samples per arm
    assert speedj_count(calls) == 0  # nothing commanded before or during the calibration
    state = backend.read_state()
    assert state.force == pytest.approx({"left": 0.0, "right": 0.0}, abs=1e-9)
    assert state.force_stamps == state.arm_stamps
    arms["10.0.0.2"].external = lambda arm: np.array([0.0, -17.0, 0.0])
    assert backend.read_state().force["right"] == pytest.approx(17.0)


def test_force_calibration_refuses_a_moving_arm_and_closes():
    arms, calls = {}, []
    f = sensor_factory(arms, calls)
    arms["10.0.0.1"] = FakeSensorUR("10.0.0.1", calls)
    arms["10.0.0.1"].qd_reading = np.array([0.0, 0.05, 0.0, 0.0, 0.0, 0.0])
    from sb3_aen.deploy import URBackend

    with pytest.raises(ForceCalibrationError, match=r"left: the arm moves .* during the force calibration"):
        URBackend(HOSTS, control_factory=f, receive_factory=f, force_sensing=True, sleep=lambda s: None)
    assert speedj_count(calls) == 0 and any(c[1] == "disconnect" for c in calls)


# -- on (fake) UR arms -----------------------------------------------------------------------------------
def test_a_squeeze_above_the_limit_stops_within_one_tick():
    backend, arms, calls = make_sensor_backend()
    ticks = {"n": 0}

    def squeeze(arm):  # the force on the right arm grows 4 N per speedJ it executed
        return np.array([0.0, 4.0 * ticks["n"], 0.0])

    arms["10.0.0.2"].external = squeeze
    real_speedj = arms["10.0.0.2"].speedJ

    def counting(qd, acceleration=0.5, time=0.0):
        ticks["n"] += 1
        real_speedj(qd, acceleration, time)

    arms["10.0.0.2"].speedJ = counting
    rep = run_loop(backend, SafetyLimits(force_limit=30.0, gripper_delta=None))
    # 7 ticks sent (28 N at the 7th reading); the 8th reading is 32 N: stopped before its command
    assert rep.safe_stopped and rep.ticks == 8
    assert rep.end_reason == "safety_force_limit: arm 'right' measured 32.0 N, above the 30 N limit"
    assert ticks["n"] == 8 and any(c[1] == "speedStop" for c in calls)
    # (the rest model splits the rest reading into vertical weight + horizontal bias, the fake's bias is not purely
    # horizontal: a few mN off as the tool turns, the ambiguity RestForce's docstring names)
    assert rep.force_peak_n["right"] == pytest.approx(32.0, abs=0.05)
    assert rep.summary()["force_peak_n"] == rep.force_peak_n


def test_a_nan_force_reading_stops_before_any_command():
    backend, arms, calls = make_sensor_backend()
    arms["10.0.0.1"].force_override = [math.nan, 0.0, 0.0, 0.0, 0.0, 0.0]
    rep = run_loop(backend, SafetyLimits(force_limit=30.0, gripper_delta=None))
    assert rep.safe_stopped and rep.ticks == 0 and rep.end_reason.startswith("safety_force_nonfinite: arm 'left'")
    assert speedj_count(calls) == 0


def test_a_short_force_reading_stops():
    backend, arms, calls = make_sensor_backend()
    arms["10.0.0.2"].force_override = [1.0, 2.0]
    rep = run_loop(backend, SafetyLimits(force_limit=30.0, gripper_delta=None))
    assert rep.end_reason.startswith("safety_force_nonfinite: arm 'right'") and speedj_count(calls) == 0


def test_a_frozen_arm_is_caught_on_its_own_clock():
    """Issue 28 item 7: one controller's clock 5000 s ahead, and that arm's readings frozen after 4 ticks."""
    arms, calls = {}, []
    f = fake_factory(arms, calls)
    from sb3_aen.deploy import URBackend

    backend = URBackend(HOSTS, control_factory=f, receive_factory=f)
    right = arms["10.0.0.2"]
    sent = {"n": 0}

    def stamp():
        return 5000.0 + 0.05 * min(sent["n"], 4)  # ahead of the left arm's clock, frozen after 4 ticks

    right.getTimestamp = stamp
    real = right.speedJ

    def counting(qd, acceleration=0.5, time=0.0):
        sent["n"] += 1
        real(qd, acceleration, time)

    right.speedJ = counting
    rep = run_loop(backend, SafetyLimits(gripper_delta=None), ticks=40)
    assert rep.safe_stopped and rep.end_reason.startswith("stale_state: arm 'right': no new reading for")
    assert rep.ticks < 10


def test_a_frozen_flange_force_stops_after_max_force_age():
    """Issue 40 item 5: getActualTCPForce frozen after tick 2 while the true force is 50 N (limit 30 N) and the
    arm's clock runs on. The sensor's values are noisy, so a 6-vector repeated exactly is a frozen reading."""
    backend, arms, _calls = make_sensor_backend()
    right = arms["10.0.0.2"]
    right.noise_n = 0.05
    real_read, real_speedj, sent = right.getActualTCPForce, right.speedJ, {"n": 0}

    def counting(qd, acceleration=0.5, time=0.0):
        sent["n"] += 1
        real_speedj(qd, acceleration, time)
        if sent["n"] == 2:
            right.force_override = real_read()  # the sensor's last reading, from now on
            right.external = lambda arm: np.array([0.0, 50.0, 0.0])  # what it would read if it were not frozen

    right.speedJ = counting
    rep = run_loop(backend, SafetyLimits(force_limit=30.0, gripper_delta=None))
    assert rep.safe_stopped and rep.end_reason.startswith("safety_force_stale: arm 'right': no new force reading for")
    assert rep.ticks <= 2 + 4  # the frozen value is new once, then 0.15 s (3 ticks) of repeats is all it may last


def test_a_still_arm_with_a_noisy_sensor_is_not_stale():
    """The other side of the rule above: an arm at rest reads the same force, but never the same 6 noisy values."""
    backend, arms, _calls = make_sensor_backend()
    for arm in arms.values():
        arm.noise_n = 0.05
    rep = run_loop(backend, SafetyLimits(force_limit=30.0, gripper_delta=None), policy=lambda s: np.zeros(6))
    assert not rep.safe_stopped and rep.ticks == 60


def test_deploy_cli_with_a_force_limit_calibrates_and_reads_the_sensor(team_export, monkeypatch, tmp_path, capsys):  # noqa: F811
    import sb3_aen.deploy.robots as robots

    real, arms, calls = robots.URBackend, {}, []

    def fake(hosts, **kwargs):
        f = sensor_factory(arms, calls)
        return real(hosts, control_factory=f, receive_factory=f, sleep=lambda s: None, **kwargs)

    monkeypatch.setattr(robots, "URBackend", fake)
    out = tmp_path / "ur"
    argv = ["deploy", str(team_export), "--ur", "left=10.0.0.1", "right=10.0.0.2", "--gripper-delta", "off",
            "--force-limit", "30", "--duration", "0.5", "--out", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ticks"] == 10 and not summary["safe_stopped"]
    assert set(summary["force_peak_n"]) == {"left", "right"} and max(summary["force_peak_n"].values()) < 1.0
    first_speedj = next(i for i, c in enumerate(calls) if c[1] == "speedJ")
    assert sum(1 for c in calls[:first_speedj] if c[1] == "getActualTCPForce") >= 50  # calibrated before moving
    header = (out / "ur_run.csv").read_text().splitlines()[0].split(",")
    assert "force.left" in header and "force.right" in header


def test_deploy_cli_refuses_a_bad_force_limit_and_reports_a_failed_calibration(team_export, monkeypatch, capsys):  # noqa: F811
    with pytest.raises(SystemExit):
        main(["deploy", str(team_export), "--sim", "--force-limit", "-3"])
    assert "expected a finite number of newtons > 0 or 'off'" in capsys.readouterr().err
    arms: dict = {}
    patch_ur_backend(monkeypatch, arms)  # FakeUR has no getActualTCPForce: the calibration cannot read a force
    argv = ["deploy", str(team_export), "--ur", "left=10.0.0.1", "right=10.0.0.2", "--gripper-delta", "off",
            "--force-limit", "30", "--duration", "0.5"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: force calibration failed, nothing was commanded: left:"), err


# -- the manifest ----------------------------------------------------------------------------------------
def test_manifest_force_limit_round_trips_and_is_validated(team_export):  # noqa: F811
    m = load_manifest(team_export)
    assert m.force_limit_n is None and "force_limit_n" not in m.to_dict()  # optional: absent when unset
    data = m.to_dict()
    data["force_limit_n"] = 25
    assert Manifest.from_dict(data).force_limit_n == 25.0
    for bad in (0, -5, "30", True, float("inf")):
        data["force_limit_n"] = bad
        with pytest.raises(ManifestError, match=r"manifest\.force_limit_n: expected a positive finite number"):
            Manifest.from_dict(data)
    data["force_limit_n"] = None
    assert Manifest.from_dict(data).force_limit_n is None


def test_export_writes_the_trained_force_limit_and_deploy_enforces_it(zips, tmp_path, capsys):  # noqa: F811
    (zips / "config.json").write_text(json.dumps({"env_kwargs": {"delta": 0.01, "force_limit": 20.0}}))
    try:
        out = tmp_path / "exp"
        assert main(["export", str(zips), "--out", str(out), "--parity-samples", "0"]) == 0
        m = load_manifest(out)
        assert m.force_limit_n == 20.0 and m.extra["delta"] == 0.01
        assert main(["export", str(zips), "--out", str(tmp_path / "e2"), "--parity-samples", "0",
                     "--force-limit", "off"]) == 0
        assert load_manifest(tmp_path / "e2").force_limit_n is None
        assert main(["export", str(zips), "--out", str(tmp_path / "e3"), "--parity-samples", "0",
                     "--force-limit", "35"]) == 0
        assert load_manifest(tmp_path / "e3").force_limit_n == 35.0
    finally:
        (zips / "config.json").unlink()
    # the export's limit is the controller's default: a kinematic dry run has no force, so it is refused
    from sb3_aen.deploy.cli import _force_limit, add_deploy_parser
    import argparse

    sub = argparse.ArgumentParser().add_subparsers()
    add_deploy_parser(sub)
    args = sub.choices["deploy"].parse_args([str(out), "--sim"])
    assert _force_limit(args) == 20.0
    args = sub.choices["deploy"].parse_args([str(out), "--sim", "--force-limit", "off"])
    assert _force_limit(args) is None


# -- the simulator ---------------------------------------------------------------------------------------
def test_sim_squeeze_never_exceeds_the_limit_for_more_than_one_tick():
    """Both grippers driven toward each other (elbow in, wrist_1 back) with the distance limits off."""
    pytest.importorskip("mujoco")
    from sb3_aen.deploy.controller import replay_in_sim

    def squeeze(_signals):
        return np.array([0.0, 0.02, -0.02, 0.0, 0.02, -0.02])

    limits = SafetyLimits(force_limit=30.0, gripper_delta=None)
    run = replay_in_sim(squeeze, policy_rate_hz=4.0, limits=limits, policy_steps=40, env_kwargs={"delta": 1.0})
    assert run.report.safe_stopped and run.report.end_reason.startswith("safety_force_limit: arm ")
    sent = np.concatenate([run.log.column("force.left"), run.log.column("force.right")])
    assert sent.max() <= 30.0  # every tick a command was sent on read at most 30 N
    assert run.report.force_peak_n and max(run.report.force_peak_n.values()) > 30.0  # the one tick above: the stop
    assert run.peak_force_n <= 30.0


def test_scripted_lift_replay_never_trips_a_30n_limit():
    pytest.importorskip("mujoco")
    from sb3_aen.deploy.controller import replay_in_sim

    run = replay_in_sim("scripted", limits=SafetyLimits(force_limit=30.0))
    assert run.success and not run.report.safe_stopped
    assert 0.0 < run.peak_force_n < 30.0


@pytest.mark.slow
@pytest.mark.parametrize("team", ["aen_td3", "td3"])
def test_shipped_team_replays_never_trip_a_30n_limit(team, tmp_path, capsys):
    from tests.test_deploy_ur import REPO

    run_dir = REPO / "checkpoints" / team
    if not run_dir.is_dir():
        pytest.skip(f"checkpoints/{team} is not shipped in this checkout")
    export = tmp_path / "export"
    assert main(["export", str(run_dir), "--out", str(export), "--parity-samples", "0"]) == 0
    assert main(["deploy", str(export), "--sim", "--force-limit", "30", "--out", str(tmp_path / "sim")]) == 0, \
        capsys.readouterr().err
    row = json.loads((tmp_path / "sim" / "summary.json").read_text())["runs"][0]
    print(f"{team}: peak handle force {row['peak_force_n']} N at 20 Hz")
    assert row["success"] and not row["controller_safe_stop"] and row["peak_force_n"] < 30.0


def test_a_force_reading_that_stops_refreshing_stops_the_loop():
    """A backend whose joint readings stay fresh while its force readings freeze: stopped once 0.15 s old."""

    class FrozenForce(KinematicBackend):
        measures_force = True

        def read_state(self):
            state = super().read_state()
            state.force = {"left": 5.0, "right": 5.0}
            state.force_stamps = {"left": min(state.timestamp, 0.2), "right": state.timestamp}  # left freezes at 0.2 s
            return state

    backend = FrozenForce({"left": np.zeros(6), "right": np.zeros(6)}, virtual_time=True)
    loop, _ = build_controller(lambda s: np.zeros(6), backend, limits=SafetyLimits(force_limit=30.0, gripper_delta=None),
                               layout=lift_layout(), policy_rate_hz=4.0)
    rep = loop.run(max_ticks=40)
    assert rep.safe_stopped and rep.end_reason.startswith("safety_force_stale: arm 'left': no new force reading for")
    assert 5 <= rep.ticks <= 8  # 0.2 s of fresh readings, then 0.15 s of frozen ones (3 ticks of 50 ms)
