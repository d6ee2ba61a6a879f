"""The `--ur` path: joint limits, calibration + forward kinematics, the pot estimator, bad readings, the CLI.

Everything runs against a fake ``ur_rtde`` (:class:`tests.test_deploy.FakeRTDE`): no arm is available. The
estimator is checked against the simulator's true pot height and tilt along the scripted lift (fast test:
the first 12 s; slow tests: the whole lift and a replay of the shipped AEN-TD3 team, which print the
error figures quoted in docs/deployment.md).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from sb3_aen.deploy import (
    Calibration,
    CalibrationError,
    ControlLoop,
    Interpolator,
    LoopConfig,
    PotEstimator,
    SafetyFilter,
    SafetyLimits,
    URBackend,
    build_controller,
    load_calibration,
    ur5e_fk,
)
from sb3_aen.deploy.cli import main
from sb3_aen.deploy.controller import lift_layout
from tests.test_deploy import Q0, FakeClock, FakeRTDE
from tests.test_deploy_cli import team_export, zips  # noqa: F401 - fixtures: a small team without shared features

REPO = Path(__file__).resolve().parents[1]
HOSTS = {"left": "10.0.0.1", "right": "10.0.0.2"}

#: The simulator's scene as a calibration file: robosuite's robot{0,1}_base bodies rotated by pi about z
#: (the DH base frame of a UR5e is turned half a turn from robosuite's base link), grip site 0.145 m
#: along the flange's z axis. ``test_sim_calibration_matches_the_scene`` derives it from the scene.
SIM_CALIBRATION = {
    "format": "sb3-aen-calibration", "version": 1, "pot_height_at_grasp": 0.870,
    "arms": {
        "left": {"base": {"position": [0.0, -0.56, 0.912], "rpy": [0.0, 0.0, -math.pi / 2]}, "tool": [0.0, 0.0, 0.145]},
        "right": {"base": {"position": [0.0, 0.56, 0.912], "rpy": [0.0, 0.0, math.pi / 2]}, "tool": [0.0, 0.0, 0.145]},
    },
}


def sim_calibration() -> Calibration:
    return Calibration.from_dict(SIM_CALIBRATION)


@pytest.fixture
def calibration_file(tmp_path):
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(SIM_CALIBRATION))
    return path


class FakeUR(FakeRTDE):
    """FakeRTDE with knobs for bad readings: a fixed ``q`` override, the timestamp, a raising getActualQ."""

    def __init__(self, host, log):
        super().__init__(host, log)
        self.q_reading = None  # when set, getActualQ returns this
        self.stamp = None  # when set, getTimestamp returns this

    def getActualQ(self):
        self.log.append((self.host, "getActualQ"))
        return list(self.q) if self.q_reading is None else list(self.q_reading)

    def getTimestamp(self):
        return self.t if self.stamp is None else self.stamp


def fake_factory(arms, calls):
    def factory(host):
        arms.setdefault(host, FakeUR(host, calls))
        return arms[host]

    return factory


def make_backend(arms=None, calls=None, **kwargs):
    arms = {} if arms is None else arms
    calls = [] if calls is None else calls
    f = fake_factory(arms, calls)
    return URBackend(HOSTS, control_factory=f, receive_factory=f, **kwargs), arms, calls


def run_loop(backend, policy=lambda s: np.full(6, 0.01), ticks=60, limits=None):
    clock = FakeClock()
    loop = ControlLoop(backend, policy, lift_layout(), Interpolator(6, 4, 20), SafetyFilter(6, limits or SafetyLimits()),
                       LoopConfig(), clock=clock, sleep=clock.sleep)
    return loop.run(max_ticks=ticks)


def speedstops(calls):
    return [c for c in calls if c[1] == "speedStop"]


# -- 1. joint limits -------------------------------------------------------------------------------------
@pytest.mark.parametrize("joint, value", [(1, 10.0), (2, -3.3), (0, 7.0)])
def test_measured_joint_outside_its_limit_safe_stops_with_the_joint_named(joint, value):
    backend, arms, calls = make_backend()
    arms["10.0.0.1"].q[joint] = value  # shoulder_lift 10 rad / elbow past -pi / shoulder_pan (not commanded)
    rep = run_loop(backend)
    name = ("shoulder_pan", "shoulder_lift", "elbow")[joint]
    assert rep.safe_stopped and rep.ticks == 0
    assert rep.end_reason.startswith(f"joint_limit: left.{name} measured at {value:.4f} rad, outside its limits")
    assert not any(c[1] == "speedJ" for c in calls) and speedstops(calls)


def test_build_controller_takes_joint_limits_from_the_backend_and_the_manifest(team_export):  # noqa: F811
    backend, arms, _ = make_backend()
    loop, _ = build_controller(team_export, backend)
    _lo, hi = loop.joint_limits["left"]
    np.testing.assert_allclose(hi, [2 * math.pi] * 2 + [math.pi] + [2 * math.pi] * 3)
    # The commanded joints' limits also reach the safety filter (slowing near a limit).
    assert loop.safety.limits.q_max is not None and loop.safety.limits.q_max[1] == pytest.approx(math.pi)
    arms["10.0.0.2"].q[1] = 10.0
    clock = FakeClock()
    loop.clock, loop.sleep = clock, clock.sleep
    rep = loop.run(max_ticks=60)
    assert rep.safe_stopped and rep.ticks == 0 and rep.end_reason.startswith("joint_limit: right.shoulder_lift")


def test_manifest_joint_limits_override_the_backends(team_export, tmp_path):  # noqa: F811
    import shutil

    from sb3_aen.deploy import ManifestError, load_manifest

    out = shutil.copytree(team_export, tmp_path / "exp")
    data = json.loads((out / "manifest.json").read_text())
    data["arms"]["left"]["q_min"] = [-3.0] * 6
    data["arms"]["left"]["q_max"] = [3.0] * 6
    (out / "manifest.json").write_text(json.dumps(data))
    assert load_manifest(out).joint_limits()["left"][1].tolist() == [3.0] * 6
    backend, arms, _ = make_backend()
    arms["10.0.0.1"].q[3] = -3.1  # inside the UR5e's +-2 pi, outside the manifest's +-3
    loop, _ = build_controller(out, backend)
    clock = FakeClock()
    loop.clock, loop.sleep = clock, clock.sleep
    rep = loop.run(max_ticks=5)
    assert rep.end_reason.startswith("joint_limit: left.wrist_1 measured at -3.1000 rad, outside its limits [-3.0000")
    data["arms"]["left"]["q_max"] = [3.0] * 5
    (out / "manifest.json").write_text(json.dumps(data))
    with pytest.raises(ManifestError, match="q_max: expected 6 numbers"):
        load_manifest(out)


# -- 2. gripper distance from forward kinematics -------------------------------------------------------
def test_gripper_distance_deviation_comes_from_forward_kinematics_of_both_arms():
    backend, arms, _ = make_backend(calibration=sim_calibration())
    s = backend.read_state()
    assert s.ok and s.extras["gripper_dist_dev"] == 0.0
    cal = sim_calibration()
    p0 = [cal.arms[a].grip_pose(Q0)[0] for a in ("left", "right")]
    assert s.extras["gripper_distance"] == pytest.approx(np.linalg.norm(p0[0] - p0[1]))
    arms["10.0.0.1"].q[1] += 0.02  # left shoulder_lift: the left grip point swings, the distance changes
    q1 = np.array(Q0)
    q1[1] += 0.02
    d1 = np.linalg.norm(cal.arms["left"].grip_pose(q1)[0] - p0[1])
    s = backend.read_state()
    assert s.extras["gripper_dist_dev"] == pytest.approx(abs(d1 - np.linalg.norm(p0[0] - p0[1])))
    assert 0.001 < s.extras["gripper_dist_dev"] < 0.05


def test_gripper_margin_stops_the_arms_on_fake_ur():
    backend, _arms, calls = make_backend(calibration=sim_calibration())
    # Only the left arm is commanded: the grippers drift apart until the 1 cm margin trips.
    rep = run_loop(backend, policy=lambda s: np.array([0.04, 0.0, 0.0, 0.0, 0.0, 0.0]), ticks=400,
                   limits=SafetyLimits(gripper_delta=0.01))
    assert rep.safe_stopped and rep.end_reason == "safety_gripper_margin" and 0 < rep.ticks < 400
    assert speedstops(calls)


def test_cli_refuses_gripper_delta_without_calibration(team_export, monkeypatch, capsys, tmp_path):  # noqa: F811
    connected = patch_ur_backend(monkeypatch)
    argv = ["deploy", str(team_export), "--ur", "left=10.0.0.1", "right=10.0.0.2", "--out", str(tmp_path)]
    for extra in (["--gripper-delta", "0.01"], []):  # explicit, and the 0.02 m default
        assert main(argv + extra) == 2
        line = one_error_line(capsys)
        assert "needs the gripper distance" in line and "--calibration FILE" in line
    assert connected == []  # refused before connecting
    # With the margin explicitly off, a policy without shared features runs without a calibration.
    assert main([*argv, "--gripper-delta", "off", "--duration", "0.25"]) == 0
    rows = list(csv.DictReader(open(tmp_path / "ur_run.csv")))
    assert len(rows) == 5


def test_cli_gripper_deviation_is_logged_with_a_calibration(team_export, monkeypatch, tmp_path, calibration_file):  # noqa: F811
    patch_ur_backend(monkeypatch)
    argv = ["deploy", str(team_export), "--ur", "left=10.0.0.1", "right=10.0.0.2", "--calibration",
            str(calibration_file), "--gripper-delta", "0.015", "--duration", "0.5", "--out", str(tmp_path / "ur_out")]
    assert main(argv) in (0, 1)  # a random tiny policy may trip the margin; the point is the column
    rows = list(csv.DictReader(open(tmp_path / "ur_out" / "ur_run.csv")))
    dev = np.array([float(r["gripper_dist_dev"]) for r in rows])
    assert len(dev) and np.all(np.isfinite(dev)) and dev[0] == 0.0


@pytest.mark.parametrize("content, message", [
    ("{", "not valid JSON"),
    ('{"arms": {}}', "missing 'arms'"),
    ('{"arms": {"left": {"base": {"position": [0, 0]}}}}', "base.position: expected a list of 3 numbers"),
    ('{"arms": {"left": {"base": {"matrix": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}}}', "not a proper rotation"),
])
def test_bad_calibration_file_is_one_line(tmp_path, content, message):
    path = tmp_path / "c.json"
    path.write_text(content)
    with pytest.raises(CalibrationError, match=message):
        load_calibration(path)


# -- 3. NaN timestamp, 4. one IP for both arms, 5. empty getActualQ --------------------------------------
@pytest.mark.parametrize("stamp", [math.nan, math.inf])
def test_non_finite_timestamp_is_a_stale_state(stamp):
    backend, arms, calls = make_backend()
    arms["10.0.0.2"].stamp = stamp
    rep = run_loop(backend)
    assert rep.safe_stopped and rep.ticks == 0 and rep.end_reason.startswith("stale_state: ")
    assert "not finite" in rep.end_reason and speedstops(calls)


def test_timestamp_that_turns_nan_mid_run_stops():
    backend, arms, _ = make_backend()
    clock = FakeClock()
    ticks = []

    def policy(s):
        ticks.append(1)
        if len(ticks) == 2:
            arms["10.0.0.1"].stamp = math.nan
        return np.zeros(6)

    loop = ControlLoop(backend, policy, lift_layout(), Interpolator(6, 4, 20), SafetyFilter(6), LoopConfig(),
                       clock=clock, sleep=clock.sleep)
    rep = loop.run(max_ticks=60)
    assert rep.safe_stopped and rep.ticks == 6 and "not finite" in rep.end_reason


@pytest.mark.parametrize("pattern", ["alternating", "backwards"])
def test_frozen_joints_with_a_stamp_that_moves_but_not_forward_stop(pattern):
    """Issue 40 item 4: right's joints frozen, its getTimestamp alternating 100/101 or running backwards: only a
    stamp newer than every earlier one is a new reading, so the loop stops within max_state_age_s."""
    backend, arms, calls = make_backend()
    right = arms["10.0.0.2"]
    right.q_reading = list(Q0)
    reads = {"n": 0}

    def stamp():
        reads["n"] += 1
        return 100.0 + reads["n"] % 2 if pattern == "alternating" else 100.0 - 0.05 * reads["n"]

    right.getTimestamp = stamp
    rep = run_loop(backend)
    assert rep.safe_stopped and rep.end_reason.startswith("stale_state: arm 'right': no new reading for"), rep.end_reason
    assert rep.ticks <= 5 and speedstops(calls)


def test_one_ip_for_both_arms_is_refused(monkeypatch, capsys, team_export, tmp_path):  # noqa: F811
    with pytest.raises(ValueError, match=r"left and right were both given the IP 10\.0\.0\.1"):
        URBackend({"left": "10.0.0.1", "right": "10.0.0.1"}, control_factory=FakeUR, receive_factory=FakeUR)
    connected = patch_ur_backend(monkeypatch)
    for pair in (["left=10.0.0.1", "right=10.0.0.1"], ["left=10.0.0.1", "left=10.0.0.2"]):
        assert main(["deploy", str(team_export), "--ur", *pair, "--gripper-delta", "off", "--out", str(tmp_path)]) == 2
        line = one_error_line(capsys)
        assert "the same IP 10.0.0.1" in line or "names arm 'left' twice" in line
    assert connected == []


@pytest.mark.parametrize("reading, reason", [
    ([], "left: getActualQ returned 0 joint angles, expected 6"),
    ([0.1, 0.2], "left: getActualQ returned 2 joint angles, expected 6"),
    ([0.0, math.nan, 0, 0, 0, 0], "left: getActualQ returned non-finite joint angles"),
])
def test_bad_getactualq_is_a_safe_stop_with_a_reason(reading, reason):
    backend, arms, calls = make_backend(calibration=sim_calibration())
    arms["10.0.0.1"].q_reading = reading
    rep = run_loop(backend)  # no IndexError escapes
    assert rep.safe_stopped and rep.ticks == 0
    assert rep.end_reason.startswith("robot_not_ok: ") and reason in rep.end_reason
    assert not any(c[1] == "speedJ" for c in calls) and speedstops(calls)


def test_getactualq_raising_is_a_safe_stop():
    backend, arms, _ = make_backend()

    def broken():
        raise RuntimeError("RTDE receive: connection lost")

    arms["10.0.0.2"].getActualQ = broken
    rep = run_loop(backend)
    assert rep.safe_stopped and "right: getActualQ failed (RuntimeError: RTDE receive: connection lost)" in rep.end_reason


# -- 6. pot estimator ------------------------------------------------------------------------------------
def test_ur5e_fk_known_pose():
    # All joints at zero: the arm lies stretched along -x of the base, flange at (a2 + a3, -(d4 + d6), d1 - d5).
    T = ur5e_fk(np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [-0.425 - 0.3922, -(0.1333 + 0.0996), 0.1625 - 0.0997], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)


def test_estimator_without_shared_calibration_is_refused():
    with pytest.raises(ValueError, match=r"shared features .*calibration"):
        make_backend(shared_features=("height", "tilt", "gap"))
    with pytest.raises(CalibrationError, match=r"no base pose for arm\(s\) \['right'\]"):
        PotEstimator(Calibration.from_dict({"arms": {"left": SIM_CALIBRATION["arms"]["left"]}}))


def _scene_calibration(env) -> Calibration:
    import mujoco

    from sb3_aen.deploy.kinematics import ArmCalibration, pose_matrix

    m, d = env.model, env.backend.data
    half_turn = np.diag([-1.0, -1.0, 1.0])
    arms = {}
    for r, arm in enumerate(("left", "right")):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"robot{r}_base")
        hand = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"robot{r}_right_hand")
        site = env.backend.index.grip_site[r]
        tool = d.xmat[hand].reshape(3, 3).T @ (d.site_xpos[site] - d.xpos[hand])
        arms[arm] = ArmCalibration(base=pose_matrix(d.xpos[b], d.xmat[b].reshape(3, 3) @ half_turn), tool=tool)
    return Calibration(arms=arms, pot_height_at_grasp=0.870)


def test_sim_calibration_matches_the_scene():
    pytest.importorskip("mujoco")
    from sb3_aen.envs.two_arm_lift import parallel_env

    env = parallel_env()
    obs, _ = env.reset(seed=0)
    scene, ours = _scene_calibration(env), sim_calibration()
    for r, arm in enumerate(("left", "right")):
        np.testing.assert_allclose(ours.arms[arm].base, scene.arms[arm].base, atol=1e-9)
        np.testing.assert_allclose(ours.arms[arm].tool, scene.arms[arm].tool, atol=1e-6)
        # Standard DH vs robosuite's UR5e model: the grip point agrees within 3 mm.
        p, _ = ours.arms[arm].grip_pose(obs[arm][:6])
        assert np.linalg.norm(p - env.backend.data.site_xpos[env.backend.index.grip_site[r]]) < 0.003
    env.close()


def estimator_errors(samples):
    """samples: (est_height, true_height, est_tilt, true_tilt) rows -> max / RMS errors."""
    a = np.asarray(samples, dtype=np.float64)
    eh, et = a[:, 0] - a[:, 1], a[:, 2] - a[:, 3]
    return {"height_max_m": float(np.abs(eh).max()), "height_rms_m": float(np.sqrt(np.mean(eh**2))),
            "tilt_max_rad": float(np.abs(et).max()), "tilt_rms_rad": float(np.sqrt(np.mean(et**2))),
            "true_height_range_m": (float(a[:, 1].min()), float(a[:, 1].max())),
            "true_tilt_max_rad": float(a[:, 3].max()), "samples": len(a)}


def scripted_lift_errors(steps: int | None):
    from sb3_aen.envs.two_arm_lift import ScriptedLift, parallel_env

    env = parallel_env()
    obs, infos = env.reset(seed=0)
    lift, est, samples = ScriptedLift(env.model), PotEstimator(sim_calibration()), []
    k = 0
    while True:
        e = est.estimate({a: obs[a][:6].astype(np.float64) for a in ("left", "right")})
        samples.append((e["pot_height"], infos["left"]["pot_height"], e["tilt"], infos["left"]["tilt"]))
        k += 1
        if steps is not None and k > steps:
            break
        obs, _r, terms, truncs, infos = env.step(lift(obs))
        if any(terms.values()) or any(truncs.values()):
            e = est.estimate({a: obs[a][:6].astype(np.float64) for a in ("left", "right")})
            samples.append((e["pot_height"], infos["left"]["pot_height"], e["tilt"], infos["left"]["tilt"]))
            break
    env.close()
    return estimator_errors(samples)


def test_estimator_tracks_the_sim_along_the_start_of_the_scripted_lift():
    pytest.importorskip("mujoco")
    err = scripted_lift_errors(steps=48)  # 12 s at 4 Hz: the pot rises ~0.2 m
    print("scripted lift, first 12 s:", err)
    assert err["true_height_range_m"][1] > 0.95
    assert err["height_max_m"] < 0.01 and err["tilt_max_rad"] < 0.002


@pytest.mark.slow
def test_estimator_along_the_whole_scripted_lift():
    err = scripted_lift_errors(steps=None)
    print("scripted lift, whole episode:", err)
    assert err["true_height_range_m"][1] > 1.3
    assert err["height_max_m"] < 0.02 and err["tilt_max_rad"] < 0.005


# -- the shipped team on fake UR arms --------------------------------------------------------------------
@pytest.fixture(scope="module")
def shipped_export(tmp_path_factory):
    pytest.importorskip("torch")
    run = REPO / "checkpoints" / "aen_td3"
    if not (run / "team" / "left.zip").is_file():
        pytest.skip("checkpoints/aen_td3 is not shipped in this checkout")
    out = tmp_path_factory.mktemp("shipped") / "aen_td3"
    assert main(["export", str(run), "--out", str(out), "--parity-samples", "0"]) == 0
    return out


def patch_ur_backend(monkeypatch, arms=None):
    """Make the CLI's URBackend connect to fake arms; returns the list of hosts connected to."""
    import sb3_aen.deploy.robots as robots

    real, connected, calls = robots.URBackend, [], []
    arms = {} if arms is None else arms

    def fake(hosts, **kwargs):
        def factory(host):
            connected.append(host)
            arms.setdefault(host, FakeUR(host, calls))
            return arms[host]

        return real(hosts, control_factory=factory, receive_factory=factory, **kwargs)

    monkeypatch.setattr(robots, "URBackend", fake)
    return connected


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def test_shipped_team_without_calibration_is_refused_before_connecting(shipped_export, monkeypatch, capsys):
    connected = patch_ur_backend(monkeypatch)
    assert main(["deploy", str(shipped_export), "--ur", "left=10.0.0.1", "right=10.0.0.2", "--gripper-delta", "off"]) == 2
    line = one_error_line(capsys)
    assert "reads the shared features height,tilt,gap" in line and "--calibration FILE" in line
    assert connected == []


def test_shipped_team_runs_on_fake_ur_end_to_end(shipped_export, monkeypatch, tmp_path, calibration_file, capsys):
    arms: dict = {}
    connected = patch_ur_backend(monkeypatch, arms)
    out = tmp_path / "ur"
    argv = ["deploy", str(shipped_export), "--ur", "left=10.0.0.1", "right=10.0.0.2",
            "--calibration", str(calibration_file), "--duration", "1.5", "--out", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    assert sorted(set(connected)) == ["10.0.0.1", "10.0.0.2"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ticks"] == 30 and not summary["safe_stopped"] and summary["policy_calls"] == 6
    rows = list(csv.DictReader(open(out / "ur_run.csv")))
    h = np.array([float(r["pot_height"]) for r in rows])
    dev = np.array([float(r["gripper_dist_dev"]) for r in rows])
    assert h[0] == pytest.approx(0.870) and np.all(np.isfinite(h)) and np.all(np.isfinite(dev))
    assert np.max(dev) < 0.02
    # The team moved the arms (speedJ integrated by the fakes), and the estimated pot rose with them.
    assert not np.allclose(arms["10.0.0.1"].q, Q0) and h[-1] > h[0]


def test_shipped_team_on_fake_ur_whole_episode_python_api(shipped_export):
    """All 1000 ticks on fake arms (kinematic: no pot physics), on a fake clock: no stop, the pot 'rises'."""
    backend, _arms, _ = make_backend(calibration=sim_calibration(), shared_features=("height", "tilt", "gap"))
    loop, log = build_controller(shipped_export, backend)
    clock = FakeClock()
    loop.clock, loop.sleep = clock, clock.sleep
    rep = loop.run(max_ticks=1000)
    assert rep.ticks == 1000 and not rep.safe_stopped, rep.end_reason
    h = log.column("pot_height")
    print("fake UR, shipped team: estimated pot height", h[0], "->", h[-1], "max dev",
          np.nanmax(log.column("gripper_dist_dev")))
    assert h[-1] > 1.1


@pytest.mark.slow
def test_estimator_along_a_replay_of_the_shipped_team(shipped_export):
    """The shipped team replayed in the simulator at 20 Hz; the estimator runs on every tick's joints."""
    from sb3_aen.deploy import SimBackend, TeamPolicy
    from sb3_aen.deploy.controller import sim_env_kwargs_for

    policy = TeamPolicy(shipped_export)
    est, samples = PotEstimator(sim_calibration()), []

    class Recording(SimBackend):
        def _update(self, obs, infos, done):
            super()._update(obs, infos, done)
            s = self._state
            e = est.estimate(s.q)
            samples.append((e["pot_height"], s.extras["pot_height"], e["tilt"], s.extras["tilt"]))

    backend = Recording(control_freq=20.0, horizon=1000, seed=0, env_kwargs=sim_env_kwargs_for(policy))
    try:
        loop, _log = build_controller(policy, backend, config=LoopConfig(realtime=False))
        rep = loop.run(max_ticks=1000)
    finally:
        backend.close()
    err = estimator_errors(samples)
    print("shipped aen_td3 replay at 20 Hz:", err, rep.end_reason)
    assert rep.ticks == 1000 and err["true_height_range_m"][1] > 1.3
    assert err["height_max_m"] < 0.03 and err["tilt_max_rad"] < 0.03
