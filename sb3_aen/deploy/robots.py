"""Robot backends behind one small interface: read the state, send joint velocities, stop.

- :class:`SimBackend`: the two-arm lift environment (:mod:`sb3_aen.envs.two_arm_lift`, real MuJoCo /
  robosuite physics) stepped once per control tick. Imported lazily, so the controller package stays
  free of the simulator's dependencies until a simulation is asked for.
- :class:`URBackend`: Universal Robots arms through ``ur_rtde`` (``pip install sb3-aen[robot]``):
  ``RTDEReceiveInterface.getActualQ()`` for the state, ``RTDEControlInterface.speedJ()`` for the
  commands, ``speedStop()`` to stop. ``ur_rtde`` is imported only when a URBackend is built.
- :class:`KinematicBackend`: integrates ``q += qd * dt`` with no physics; for dry runs and benchmarks.

A backend that drives several arms takes one full joint-velocity vector per arm; the controller's
:class:`~sb3_aen.deploy.policy.CommandLayout` fills the joints no policy commands with zeros.
"""

from __future__ import annotations

import abc
import importlib
import ipaddress
import math
import socket
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from sb3_aen.deploy.force import ForceCalibrationError, RestForce
from sb3_aen.deploy.kinematics import (
    DEFAULT_GAP_DELTA,
    UR5E_Q_MAX,
    UR5E_Q_MIN,
    Calibration,
    PotEstimator,
    shared_vector,
    ur5e_fk,
)
from sb3_aen.deploy.manifest import LIFT_ACTUATED_JOINTS, UR_JOINTS

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

#: arm name -> (lower, upper) joint-position limits (rad), one value per joint of the arm.
JointLimits = dict[str, tuple[np.ndarray, np.ndarray]]


@dataclass
class RobotState:
    """One reading of the robot(s).

    :param timestamp: when the backend measured it, on the backend's own clock (s). The controller
        calls the state stale when this stops advancing.
    :param q: arm name -> measured joint angles (rad).
    :param extras: other measured signals: ``pot_height`` (m), ``tilt`` (rad), ``gripper_dist_dev`` (m),
        and in simulation ``safety_stop`` / ``is_success`` and ``shared`` (the env's shared features).
    :param ok: False if the backend knows the reading is unusable (disconnected, protective stop...).
    :param reason: why it is not ok.
    :param done: the episode is over (simulation only): the controller ends the run normally.
    :param arm_stamps: arm name -> when that arm's reading was taken, on *its own* clock (s). Two robot
        controllers keep two clocks, so the loop judges each arm's staleness against that arm's previous
        stamp; without them it judges ``timestamp``.
    :param force: arm name -> measured force at the gripper (N), for the force watchdog
        (:mod:`sb3_aen.deploy.force`); empty when the backend measures none.
    :param force_stamps: arm name -> when each force was measured (s, the arm's clock): the force watchdog calls
        a reading fresh only when its stamp rises above every earlier one. A backend whose clock runs on while its
        force sensor may freeze stamps a reading by when its values last changed (:class:`URBackend`).
    """

    timestamp: float
    q: dict[str, np.ndarray]
    extras: dict[str, float] = field(default_factory=dict)
    ok: bool = True
    reason: str = ""
    done: bool = False
    arm_stamps: dict[str, float] = field(default_factory=dict)
    force: dict[str, float] = field(default_factory=dict)
    force_stamps: dict[str, float] = field(default_factory=dict)

    def signals(self) -> dict[str, Any]:
        """Name -> value, in the naming of manifest observation fields (``"left.q"``, ``"pot_height"``)."""
        out: dict[str, Any] = {f"{arm}.q": q for arm, q in self.q.items()}
        out.update(self.extras)
        return out


class RobotBackend(abc.ABC):
    """The interface the control loop drives.

    :attr arms: arm name -> joint names, in the order :meth:`send_joint_velocities` expects.
    :attr joint_limits: arm name -> (lower, upper) position limits of its joints (rad), or ``None`` when
        the backend knows none. The control loop checks every measured joint against them each tick.
    :attr measures_force: the states carry a force per arm (``RobotState.force``), so a force limit can be
        enforced; a controller with a force limit refuses a backend without.
    """

    arms: dict[str, tuple[str, ...]]
    joint_limits: JointLimits | None = None
    measures_force: bool = False

    @abc.abstractmethod
    def read_state(self) -> RobotState:
        """The latest measured state (must not block longer than a fraction of a tick)."""

    @abc.abstractmethod
    def send_joint_velocities(self, qd: Mapping[str, np.ndarray]) -> None:
        """Command joint velocities (rad/s), one full vector per arm."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Bring every arm to rest now. Must be safe to call repeatedly and after errors."""

    def close(self) -> None:  # noqa: B027 - optional hook: most backends hold nothing to release
        """Release connections; the default does nothing."""

    #: A backend with its own notion of time (a simulator) sets these; the loop then runs on it
    #: instead of the wall clock. ``None`` means real time.
    clock: Callable[[], float] | None = None

    def __enter__(self) -> RobotBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.stop()
        finally:
            self.close()


class KinematicBackend(RobotBackend):
    """Arms that move exactly as commanded: ``q += qd * dt`` per send. No physics; for dry runs.

    :param q0: arm name -> initial joint angles.
    :param dt: time a command is applied for (s), normally the control period.
    :param virtual_time: advance a simulated clock by ``dt`` per send instead of using the wall clock.
    """

    def __init__(self, q0: Mapping[str, Sequence[float]], dt: float = 0.05, virtual_time: bool = False) -> None:
        self.arms = {arm: UR_JOINTS if len(q) == len(UR_JOINTS) else tuple(f"joint{i}" for i in range(len(q)))
                     for arm, q in q0.items()}
        self.q = {arm: np.asarray(q, dtype=np.float64).copy() for arm, q in q0.items()}
        self.dt = float(dt)
        self._t = 0.0
        self.virtual_time = virtual_time
        if virtual_time:
            self.clock = lambda: self._t
        self.sent: list[dict[str, np.ndarray]] = []
        self.stops = 0

    def read_state(self) -> RobotState:
        t = self._t if self.virtual_time else time.monotonic()
        return RobotState(timestamp=t, q={a: q.copy() for a, q in self.q.items()})

    def send_joint_velocities(self, qd: Mapping[str, np.ndarray]) -> None:
        self.sent.append({a: np.asarray(v, dtype=np.float64).copy() for a, v in qd.items()})
        for arm, v in qd.items():
            self.q[arm] += np.asarray(v, dtype=np.float64) * self.dt
        self._t += self.dt

    def stop(self) -> None:
        self.stops += 1


class SimBackend(RobotBackend):
    """The two-arm lift in simulation, one environment step per control tick.

    The environment (``sb3_aen.envs.two_arm_lift.parallel_env``) is imported here, not at module import,
    so the controller stays importable without MuJoCo/robosuite. Each :meth:`send_joint_velocities`
    steps the physics by one control period; the backend's :attr:`clock` is simulated time, so a replay
    runs as fast as the physics allows unless the loop is asked to pace it in real time. Each state
    carries the force of each gripper on its pot handle (``RobotState.force``, N), for the force watchdog.

    :param control_freq: environment control frequency (Hz), the controller's tick rate.
    :param horizon: episode length in control ticks (200 policy steps at 4 Hz = 1000 ticks at 20 Hz).
    :param seed: reset seed.
    :param env_kwargs: more keyword arguments for ``parallel_env`` (``backend``, ``delta``...).
    :param env: an already built environment to use instead (it must follow the same contract).
    """

    clock: Callable[[], float]  # set in __init__: simulated time

    def __init__(
        self,
        control_freq: float = 20.0,
        horizon: int = 1000,
        seed: int | None = 0,
        env_kwargs: Mapping[str, Any] | None = None,
        env: Any = None,
    ) -> None:
        if env is None:
            from sb3_aen.envs.two_arm_lift import parallel_env  # heavy: MuJoCo; the deploy side runs without the simulator

            kwargs = {"backend": "mujoco", **dict(env_kwargs or {})}
            env = parallel_env(control_freq=control_freq, horizon=horizon, **kwargs)
        self.env = env
        self.agents = tuple(env.possible_agents)
        self.arms = {a: UR_JOINTS for a in self.agents}
        space = env.observation_space(self.agents[0]) if callable(getattr(env, "observation_space", None)) else None
        if space is not None and getattr(space, "shape", None) is not None and space.shape[0] >= len(UR_JOINTS):
            lo = np.asarray(space.low, dtype=np.float64)[: len(UR_JOINTS)]
            hi = np.asarray(space.high, dtype=np.float64)[: len(UR_JOINTS)]
            if np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi):
                self.joint_limits = {a: (lo.copy(), hi.copy()) for a in self.agents}
        # The lift env actuates shoulder_lift, elbow, wrist_1 and holds the other joints itself.
        self.actuated = tuple(UR_JOINTS.index(j) for j in LIFT_ACTUATED_JOINTS)
        self.dt = 1.0 / float(control_freq)
        self._ticks = 0
        self.clock = lambda: self._ticks * self.dt
        # The gripper-on-handle contact force the training env's force_limit checks (newtons, per arm).
        self._handle_forces = getattr(env, "handle_forces", None)
        self.measures_force = self._handle_forces is not None
        obs, infos = env.reset(seed=seed)
        self._update(obs, infos, done=False)

    def _update(self, obs: Mapping[str, np.ndarray], infos: Mapping[str, Mapping[str, Any]], done: bool) -> None:
        extras: dict[str, float] = {}
        info = infos.get(self.agents[0], {}) if infos else {}
        for key in ("pot_height", "tilt", "gripper_dist_dev", "safety_stop", "is_success"):
            if key in info:
                extras[key] = float(info[key])
        q = {a: np.asarray(obs[a], dtype=np.float64)[: len(UR_JOINTS)].copy() for a in self.agents}
        state = RobotState(timestamp=self.clock(), q=q, extras=extras, done=done)
        if self._handle_forces is not None:
            norms = np.linalg.norm(self._handle_forces.read(), axis=1)
            state.force = {a: float(norms[i]) for i, a in enumerate(self.agents)}
            state.force_stamps = {a: state.timestamp for a in self.agents}
        if getattr(self.env, "shared_observation_space", None) is not None:
            # Policies trained with shared features read them as the "shared" observation field.
            state.extras["shared"] = np.asarray(self.env.shared_observation(), dtype=np.float64)  # type: ignore[assignment]
        self._state = state

    def read_state(self) -> RobotState:
        return self._state

    def send_joint_velocities(self, qd: Mapping[str, np.ndarray]) -> None:
        if self._state.done:
            raise RuntimeError("SimBackend: the episode has ended; no more commands can be sent")
        actions = {}
        for a in self.agents:
            v = np.asarray(qd[a], dtype=np.float64)
            held = np.delete(v, self.actuated)
            if np.any(held != 0.0):
                raise ValueError(f"SimBackend: arm '{a}' got velocities for joints the lift env holds fixed: {v}")
            actions[a] = v[list(self.actuated)].astype(np.float32)
        obs, _rew, terms, truncs, infos = self.env.step(actions)
        self._ticks += 1
        done = any(terms.values()) or any(truncs.values()) if terms else True
        self._update(obs, infos, done=done)

    def stop(self) -> None:
        # Zero velocity for one tick, so the recorded trajectory ends at rest (as speedStop would).
        if not self._state.done:
            self.send_joint_velocities({a: np.zeros(len(UR_JOINTS)) for a in self.agents})

    def close(self) -> None:
        close = getattr(self.env, "close", None)
        if close is not None:
            close()


def _is_number(value: Any) -> bool:
    """A real number, as a sensor reports one: not a string, bytes or a bool (which numpy would read as numbers)."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def host_key(host: str) -> str:
    """What two host strings are compared by: the IPv4/IPv6 address they denote (``10.0.0.01`` and ``10.0.0.1`` are
    one controller, as the socket layer reads them), else the lower-cased name."""
    text = str(host).strip().lower()
    try:
        return socket.inet_ntoa(socket.inet_aton(text))  # IPv4, as connect() parses it (leading zeros included)
    except OSError:
        pass
    try:
        return str(ipaddress.ip_address(text.strip("[]")))
    except ValueError:
        return text


def _default_factory(module: str, cls: str) -> Callable[[str], Any]:
    # importlib directly, not sb3_aen.common.imports: the robot-side controller imports nothing from the rest of
    # sb3_aen (it runs on a host with numpy + onnxruntime + ur_rtde)
    def make(host: str) -> Any:
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:
            raise ImportError(
                f"the UR backend needs ur_rtde ({module} is missing): pip install 'sb3-aen[robot]'") from exc
        return getattr(mod, cls)(host)

    return make


class URBackend(RobotBackend):
    """Universal Robots arms over RTDE with ``ur_rtde``, one control and one receive interface per arm.

    Every reading is checked: ``getActualQ()`` must return 6 finite angles (an empty or short list, or an
    exception from the interface, makes the state not ok, so the loop safe-stops with the reason). The
    arms' joint limits (:attr:`joint_limits`, UR5e defaults: +-2 pi, elbow +-pi) are checked by the loop
    every tick.

    :param hosts: arm name -> robot IP, e.g. ``{"left": "192.168.1.10", "right": "192.168.1.11"}``; every
        arm needs its own controller, so two arms with one IP are refused.
    :param acceleration: ``speedJ`` acceleration of the leading joint (rad/s^2). The safety filter already
        bounds the command change per tick; this is the robot-side ramp between two commands.
    :param speedj_time: ``speedJ`` time argument (s); 0 returns immediately, which a fixed-rate loop wants.
    :param stop_deceleration: ``speedStop`` deceleration (rad/s^2).
    :param calibration: the bases' placement (:class:`~sb3_aen.deploy.kinematics.Calibration`, e.g. from
        ``--calibration FILE``). With it and two arms, a :class:`~sb3_aen.deploy.kinematics.PotEstimator`
        computes from UR5e forward kinematics of the measured joints the gripper distance
        (``gripper_dist_dev = |d_t - d_0|``, ``d_0`` at the first reading, the grasped start), and the
        pot's ``pot_height``, ``tilt`` and ``gap``, reported in the state's extras.
    :param shared_features: names of the ``shared`` observation a policy reads (``("height", "tilt",
        "gap")`` for the shipped teams); needs ``calibration``.
    :param gap_delta: the delta ``gap`` is measured in (the one the policy was trained with, 0.02 m).
    :param joint_limits: arm name -> (lower, upper) limits (rad); default the UR5e's for every arm.
    :param force_sensing: read each arm's flange force (``getActualTCPForce()``) every tick into
        ``RobotState.force``, compensated by a rest reading taken when the backend connects
        (:meth:`calibrate_force`; the arms must be at rest, holding the part): needed for a force limit.
    :param force_samples: rest readings averaged by that calibration.
    :param sleep: pause between those readings (s -> None); default ``time.sleep``.
    :param base_in_world: older alternative to ``calibration``: arm name -> 4x4 base pose; the gripper
        distance is then taken from ``getActualTCPPose()`` (the TCP configured on the robot).
    :param control_factory: ``host -> control interface``; default ``rtde_control.RTDEControlInterface``.
    :param receive_factory: ``host -> receive interface``; default ``rtde_receive.RTDEReceiveInterface``.
    """

    def __init__(
        self,
        hosts: Mapping[str, str],
        acceleration: float = 0.5,
        speedj_time: float = 0.0,
        stop_deceleration: float = 2.0,
        base_in_world: Mapping[str, np.ndarray] | None = None,
        control_factory: Callable[[str], Any] | None = None,
        receive_factory: Callable[[str], Any] | None = None,
        calibration: Calibration | None = None,
        shared_features: Sequence[str] = (),
        gap_delta: float = DEFAULT_GAP_DELTA,
        joint_limits: Mapping[str, tuple[ArrayLike, ArrayLike]] | None = None,
        force_sensing: bool = False,
        force_samples: int = 25,
        sleep: Callable[[float], None] | None = None,
    ) -> None:
        if not hosts:
            raise ValueError("URBackend needs at least one arm: hosts={'left': '192.168.1.10', ...}")
        by_ip: dict[str, list[str]] = {}
        for arm, host in hosts.items():
            by_ip.setdefault(host_key(host), []).append(arm)
        shared_ip = {ip: arms for ip, arms in by_ip.items() if len(arms) > 1}
        if shared_ip:
            ip, arms = next(iter(shared_ip.items()))
            raise ValueError(f"arms {' and '.join(arms)} were both given the IP {ip}: every arm needs its own "
                             "controller (e.g. left=192.168.1.10 right=192.168.1.11)")
        self.arms = {arm: UR_JOINTS for arm in hosts}
        self.joint_limits = {
            arm: (np.asarray(lo, dtype=np.float64).copy(), np.asarray(hi, dtype=np.float64).copy())
            for arm, (lo, hi) in (joint_limits or {a: (UR5E_Q_MIN, UR5E_Q_MAX) for a in hosts}).items()}
        self.acceleration = float(acceleration)
        self.speedj_time = float(speedj_time)
        self.stop_deceleration = float(stop_deceleration)
        self.base_in_world = {a: np.asarray(T, dtype=np.float64) for a, T in (base_in_world or {}).items()}
        if self.base_in_world and set(self.base_in_world) != set(hosts):
            raise ValueError(f"base_in_world must give a pose for every arm {sorted(hosts)}")
        self.estimator: PotEstimator | None = None
        if calibration is not None:
            if len(hosts) != 2:
                raise ValueError(f"the calibration's pot estimate needs two arms, got {sorted(hosts)}")
            self.estimator = PotEstimator(calibration, tuple(hosts), gap_delta=gap_delta)
        self.shared_features = tuple(shared_features)
        if self.shared_features and self.estimator is None:
            raise ValueError(f"the policy reads shared features {list(self.shared_features)} that a UR arm does not "
                             "measure; give the bases' placement (calibration=..., --calibration FILE) so they are "
                             "estimated from the arms' forward kinematics")
        make_c = control_factory or _default_factory("rtde_control", "RTDEControlInterface")
        make_r = receive_factory or _default_factory("rtde_receive", "RTDEReceiveInterface")
        # Receive interfaces first: if a control connection fails, nothing has been commanded yet.
        self.receive = {arm: make_r(host) for arm, host in hosts.items()}
        self.control = {arm: make_c(host) for arm, host in hosts.items()}
        self._d0: float | None = None
        self.rest_force: dict[str, RestForce] = {}
        self._force_last: dict[str, tuple[np.ndarray, float]] = {}  # arm -> (last 6 values, stamp they first came at)
        self.measures_force = bool(force_sensing)
        if self.measures_force:
            try:
                self.calibrate_force(force_samples, sleep or time.sleep)
            except BaseException:
                self.close()  # nothing was commanded; do not leave the connections open
                raise

    def calibrate_force(self, samples: int = 25, sleep: Callable[[float], None] = time.sleep,
                        interval_s: float = 0.01) -> dict[str, RestForce]:
        """Take each arm's rest force (``samples`` readings ``interval_s`` apart; 25 x 10 ms by default).

        Call it with the arms at rest at the grasped start, before the first command: what the sensor reads
        then (the part's weight share, a residual payload, the sensor's bias) is subtracted from every later
        reading (:class:`~sb3_aen.deploy.force.RestForce`). Raises ``ForceCalibrationError`` if an arm moves
        (``getActualQd`` above 0.01 rad/s) or reports no usable force meanwhile.
        """
        if not (isinstance(samples, int) and samples >= 1):
            raise ValueError(f"force calibration needs a positive number of samples, got {samples!r}")
        readings: dict[str, list[np.ndarray]] = {arm: [] for arm in self.receive}
        for k in range(samples):
            for arm, r in self.receive.items():
                if hasattr(r, "getActualQd"):
                    qd = np.asarray(r.getActualQd(), dtype=np.float64)
                    if qd.size and np.max(np.abs(qd)) > 0.01:
                        raise ForceCalibrationError(f"{arm}: the arm moves ({np.max(np.abs(qd)):.3f} rad/s) during the force "
                                           "calibration; it must be at rest, holding the part")
                f = self._read_tcp_force(r)[:3]
                if not np.all(np.isfinite(f)):
                    raise ForceCalibrationError(f"{arm}: getActualTCPForce gave no usable reading during the "
                                                "force calibration")
                readings[arm].append(f)
            if k + 1 < samples:
                sleep(interval_s)
        for arm, r in self.receive.items():
            q = np.asarray(r.getActualQ(), dtype=np.float64)
            if q.shape != (len(UR_JOINTS),) or not np.all(np.isfinite(q)):
                raise ForceCalibrationError(f"{arm}: no usable joint angles for the force calibration's tool orientation")
            self.rest_force[arm] = RestForce.from_samples(readings[arm], ur5e_fk(q)[:3, :3])
        return dict(self.rest_force)

    @staticmethod
    def _read_tcp_force(r: Any) -> np.ndarray:
        """``getActualTCPForce()`` (Fx, Fy, Fz in N, Tx, Ty, Tz in Nm; base frame); NaN when unusable."""
        try:
            raw = r.getActualTCPForce()
            values = list(raw) if isinstance(raw, (list, tuple, np.ndarray)) else []
        except Exception:  # a dropped connection raises from ur_rtde: a NaN force stops the loop
            return np.full(6, np.nan)
        # numbers only: numpy would read "12" (or True) as 12.0 (1.0), a reading no sensor gave
        if len(values) != 6 or not all(_is_number(v) for v in values):
            return np.full(6, np.nan)
        return np.asarray(values, dtype=np.float64)

    def _read_force(self, arm: str, r: Any, q: np.ndarray, stamp: float) -> tuple[float, float]:
        """The arm's force beyond holding still (N), and its stamp: ``stamp`` at the last tick its six values changed.

        ``getTimestamp`` is the controller's clock; it runs on while ``getActualTCPForce`` may be frozen (a hung
        sensor, a stalled data path). The sensor's values are noisy, so six values repeated exactly are no new
        measurement: their stamp stays, and the watchdog stops once it is ``max_force_age_s`` old.
        """
        raw = self._read_tcp_force(r)
        last = self._force_last.get(arm)
        if last is None or not np.array_equal(raw, last[0]):
            self._force_last[arm] = last = (raw, stamp)
        f = raw[:3]
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(q))):
            return math.nan, last[1]
        rest = self.rest_force.get(arm)
        if rest is None:
            return math.nan, last[1]  # never calibrated: the watchdog stops rather than trust an uncompensated reading
        return float(np.linalg.norm(rest.external(f, ur5e_fk(q)[:3, :3]))), last[1]

    def _gripper_dev(self) -> dict[str, float]:
        if len(self.base_in_world) != 2:
            return {}
        points = []
        for arm, T in self.base_in_world.items():
            tcp = np.asarray(self.receive[arm].getActualTCPPose(), dtype=np.float64)[:3]
            points.append(T[:3, :3] @ tcp + T[:3, 3])
        d = float(np.linalg.norm(points[0] - points[1]))
        if self._d0 is None:
            self._d0 = d
        return {"gripper_distance": d, "gripper_dist_dev": abs(d - self._d0)}

    def _read_q(self, arm: str, r: Any, problems: list[str]) -> np.ndarray:
        try:
            raw = r.getActualQ()
            q = np.asarray(raw if raw is not None else [], dtype=np.float64).reshape(-1)
        except Exception as exc:  # a dropped connection raises from ur_rtde; report it, do not crash the tick
            problems.append(f"{arm}: getActualQ failed ({type(exc).__name__}: {exc})")
            return np.full(len(UR_JOINTS), np.nan)
        if q.shape != (len(UR_JOINTS),):
            problems.append(f"{arm}: getActualQ returned {q.size} joint angles, expected {len(UR_JOINTS)}")
            return np.full(len(UR_JOINTS), np.nan)
        if not np.all(np.isfinite(q)):
            problems.append(f"{arm}: getActualQ returned non-finite joint angles {q.tolist()}")
        return q

    @staticmethod
    def _read_stamp(r: Any) -> float:
        if not hasattr(r, "getTimestamp"):
            return time.monotonic()
        try:
            return float(r.getTimestamp())
        except (TypeError, ValueError):
            return math.nan  # the loop treats a non-finite timestamp as stale

    @staticmethod
    def _check_receive(arm: str, r: Any, problems: list[str]) -> None:
        if hasattr(r, "isConnected") and not r.isConnected():
            problems.append(f"{arm}: receive interface disconnected")
        for flag in ("isProtectiveStopped", "isEmergencyStopped"):
            if hasattr(r, flag) and getattr(r, flag)():
                problems.append(f"{arm}: {flag[2:]}")

    def read_state(self) -> RobotState:
        q, stamps = {}, {}
        problems: list[str] = []
        force: dict[str, float] = {}
        force_stamps: dict[str, float] = {}
        for arm, r in self.receive.items():
            self._check_receive(arm, r, problems)
            q[arm] = self._read_q(arm, r, problems)
            stamps[arm] = self._read_stamp(r)
            if self.measures_force:
                force[arm], force_stamps[arm] = self._read_force(arm, r, q[arm], stamps[arm])
        for arm, c in self.control.items():
            if hasattr(c, "isConnected") and not c.isConnected():
                problems.append(f"{arm}: control interface disconnected")
        extras: dict[str, Any] = {}
        if not problems:
            if self.estimator is not None:
                extras.update(self.estimator.estimate(q))
                if self.shared_features:
                    extras["shared"] = shared_vector(extras, self.shared_features)
            else:
                extras.update(self._gripper_dev())
        # Each arm's own clock: the loop judges each arm's staleness against its own previous stamp (a min() over
        # two controllers' clocks hides a frozen arm whose clock runs ahead). ``timestamp`` stays for logs.
        values = list(stamps.values())
        stamp = math.nan if any(not math.isfinite(t) for t in values) else min(values)
        return RobotState(timestamp=stamp, q=q, extras=extras, ok=not problems, reason="; ".join(problems),
                          arm_stamps=dict(stamps), force=force, force_stamps=force_stamps)

    def send_joint_velocities(self, qd: Mapping[str, np.ndarray]) -> None:
        for arm, c in self.control.items():
            v = [float(x) for x in qd[arm]]
            if len(v) != len(UR_JOINTS) or not all(math.isfinite(x) for x in v):
                raise ValueError(f"URBackend: arm '{arm}' needs 6 finite joint velocities, got {v}")
            c.speedJ(v, self.acceleration, self.speedj_time)

    def stop(self) -> None:
        errors = []
        for arm, c in self.control.items():
            try:
                c.speedStop(self.stop_deceleration)
            except Exception as exc:  # keep stopping the other arms
                errors.append(f"{arm}: {exc}")
        if errors:
            raise RuntimeError("speedStop failed on " + "; ".join(errors))

    def close(self) -> None:
        for c in self.control.values():
            for name in ("stopScript", "disconnect"):
                fn = getattr(c, name, None)
                if fn is not None:
                    try:
                        fn()
                    except Exception:
                        pass  # closing after a failure must not mask the original error
        for r in self.receive.values():
            fn = getattr(r, "disconnect", None)
            if fn is not None:
                try:
                    fn()
                except Exception:
                    pass
