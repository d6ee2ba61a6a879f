"""Assemble a controller from an export folder and a backend, and replay policies in simulation."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from sb3_aen.deploy.interpolator import Interpolator, tick_ratio
from sb3_aen.deploy.loop import ControlLoop, LoopConfig, LoopReport
from sb3_aen.deploy.manifest import LIFT_ACTUATED_JOINTS, UR_JOINTS
from sb3_aen.deploy.policy import CommandLayout, TeamPolicy
from sb3_aen.deploy.robots import RobotBackend, SimBackend
from sb3_aen.deploy.runlog import RunLog
from sb3_aen.deploy.safety import SafetyFilter, SafetyLimits


def build_controller(
    policy: str | Path | TeamPolicy | Callable[[Mapping[str, Any]], np.ndarray],
    backend: RobotBackend,
    control_rate_hz: float = 20.0,
    interpolate: bool = True,
    limits: SafetyLimits | None = None,
    config: LoopConfig | None = None,
    layout: CommandLayout | None = None,
    policy_rate_hz: float | None = None,
    joint_limits: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
) -> tuple[ControlLoop, RunLog]:
    """A ready :class:`ControlLoop` (and its :class:`RunLog`) for an exported policy on ``backend``.

    :param policy: an export folder, a loaded :class:`TeamPolicy`, or any ``signals -> action`` callable
        (then give ``layout`` and ``policy_rate_hz``).
    :param backend: the robot(s) to drive; its arms must include every arm the policy commands.
    :param control_rate_hz: loop rate; must be a whole multiple of the policy rate.
    :param interpolate: linear interpolation between actions (True) or zero-order hold (False).
    :param limits: safety limits (defaults: :class:`SafetyLimits`).
    :param config: loop timing and stop rules; its rate is replaced by ``control_rate_hz``.
    :param layout: command layout, for a policy that is not a :class:`TeamPolicy`.
    :param policy_rate_hz: policy rate, for a policy that is not a :class:`TeamPolicy`.
    :param joint_limits: arm -> (lower, upper) joint limits (rad) the loop checks every measured joint
        against each tick. Default: the manifest's (``arms.<arm>.q_min/q_max``) where it has them, else
        the backend's (``backend.joint_limits``: the UR5e's on a :class:`URBackend`). The commanded joints'
        limits also go to the safety filter (``q_min``/``q_max``) unless ``limits`` sets its own, so a
        joint about to cross one is slowed within the change limit.
    """
    if isinstance(policy, (str, Path)):
        policy = TeamPolicy(policy)
    if isinstance(policy, TeamPolicy):
        layout = policy.layout
        policy_rate_hz = policy.policy_rate_hz
    if layout is None or policy_rate_hz is None:
        raise ValueError("a policy that is not a TeamPolicy needs layout= and policy_rate_hz=")
    missing = sorted(set(layout.arms) - set(backend.arms))
    if missing:
        raise ValueError(f"the policy commands arms {missing} that the backend does not have (it has {sorted(backend.arms)})")
    for arm, joints in layout.arms.items():
        if tuple(joints) != tuple(backend.arms[arm]):
            raise ValueError(f"arm '{arm}': policy joints {list(joints)} differ from the backend's {list(backend.arms[arm])}")
    _check_force_sensing(limits, backend)
    config = replace(config or LoopConfig(), control_rate_hz=control_rate_hz)
    if joint_limits is None:
        merged = dict(backend.joint_limits or {})
        if isinstance(policy, TeamPolicy):
            merged.update(policy.manifest.joint_limits())
        joint_limits = merged
    limits = limits or SafetyLimits()
    if limits.q_min is None and joint_limits and all(arm in joint_limits for arm, _ in layout.slots):
        limits = replace(limits, q_min=np.array([joint_limits[arm][0][j] for arm, j in layout.slots]),
                         q_max=np.array([joint_limits[arm][1][j] for arm, j in layout.slots]))
    interp = Interpolator(layout.size, policy_rate_hz, control_rate_hz, interpolate=interpolate)
    safety = SafetyFilter(layout.size, limits, control_rate_hz)
    log = RunLog(layout.slot_names())
    return ControlLoop(backend, policy, layout, interp, safety, config, log=log, joint_limits=joint_limits), log


def _check_force_sensing(limits: SafetyLimits | None, backend: RobotBackend) -> None:
    if limits is not None and limits.force_limit is not None and not backend.measures_force:
        raise ValueError(f"a force limit of {limits.force_limit:g} N needs a backend that measures force; "
                         f"{type(backend).__name__} does not (on a UR: URBackend(force_sensing=True))")


def lift_layout(arms: Sequence[str] = ("left", "right")) -> CommandLayout:
    """The two-arm lift's command layout: shoulder_lift, elbow, wrist_1 of each arm, arm by arm."""
    return CommandLayout(arms={a: UR_JOINTS for a in arms},
                         slots=tuple((a, UR_JOINTS.index(j)) for a in arms for j in LIFT_ACTUATED_JOINTS))


@dataclass
class SimRun:
    """Result of one simulated replay."""

    label: str
    report: LoopReport
    log: RunLog
    max_pot_height: float
    final_pot_height: float
    env_safety_stop: bool
    success: bool
    smoothness: dict[str, float] = field(default_factory=dict)
    peak_force_n: float = float("nan")  # largest gripper-on-handle force of the replay (N)

    def row(self) -> dict[str, Any]:
        return {
            "run": self.label, "ticks": self.report.ticks, "end": self.report.end_reason,
            "max_pot_height_m": round(self.max_pot_height, 4), "final_pot_height_m": round(self.final_pot_height, 4),
            "env_safety_stop": self.env_safety_stop, "controller_safe_stop": self.report.safe_stopped,
            "success": self.success, "refused": int(self.report.safety_counts.get("delta_refused", 0)),
            "delta_exceeded": int(self.report.safety_counts.get("delta_exceeded", 0)),
            "max_cmd_step": round(self.smoothness.get("max_step", 0.0), 5),
            "rms_cmd_step": round(self.smoothness.get("rms_step", 0.0), 6),
            "peak_force_n": round(self.peak_force_n, 2),
        }


class ScriptedLiftPolicy:
    """The environment's scripted reference lift as a controller policy (``signals -> flat command``).

    :param model: the simulator's compiled MuJoCo model (for the lift's kinematics).
    :param arms: arm order of the flat command (the :func:`lift_layout` order).
    """

    def __init__(self, model: Any, arms: Sequence[str] = ("left", "right")) -> None:
        from sb3_aen.envs.two_arm_lift import ScriptedLift  # heavy: MuJoCo; the deploy side runs without the simulator

        self.lift = ScriptedLift(model)
        self.arms = tuple(arms)

    def __call__(self, signals: Mapping[str, Any]) -> np.ndarray:
        return np.concatenate([self.lift.arm_action(a, np.asarray(signals[f"{a}.q"])) for a in self.arms]).astype(np.float64)


# Shared features a policy may observe, by the size of its "shared" observation field (the two-arm lift's
# names, see sb3_aen.envs.two_arm_lift.task.SHARED_FEATURES; spelled out here because deploy imports no env).
_SHARED_BY_SIZE = {2: "height,tilt", 3: "height,tilt,gap"}


def sim_env_kwargs_for(policy: TeamPolicy) -> dict[str, Any] | None:
    """Simulator arguments that give ``policy`` the shared features it was trained on (None: it uses none)."""
    sizes = {f.size for p in policy.policies for f in p.entry.observation_fields if f.name == "shared"}
    if not sizes:
        return None
    if len(sizes) != 1 or next(iter(sizes)) not in _SHARED_BY_SIZE:
        raise ValueError(f"cannot tell which shared features a 'shared' field of size {sorted(sizes)} holds")
    return {"shared_features": _SHARED_BY_SIZE[next(iter(sizes))]}


def replay_in_sim(
    policy: str | Path | TeamPolicy | Callable[[Mapping[str, Any]], np.ndarray],
    label: str = "",
    control_rate_hz: float = 20.0,
    interpolate: bool = True,
    limits: SafetyLimits | None = None,
    policy_steps: int = 200,
    policy_rate_hz: float | None = None,
    seed: int = 0,
    env_kwargs: Mapping[str, Any] | None = None,
    realtime: bool = False,
    success_height: float = 1.3,
) -> SimRun:
    """Replay a policy in the two-arm lift simulator through the full controller.

    The episode lasts ``policy_steps`` policy periods (200 at 4 Hz, as in training), i.e.
    ``policy_steps * control_rate / policy_rate`` control ticks.

    :param policy: export folder / :class:`TeamPolicy`; ``"scripted"`` for the env's scripted reference
        lift (at ``policy_rate_hz``, default 4 Hz); or a ``signals -> action`` callable in the
        :func:`lift_layout` order (then give ``policy_rate_hz``).
    :param realtime: pace the loop on the wall clock (as on hardware) instead of simulated time.
    """
    scripted = isinstance(policy, str) and policy == "scripted"
    if scripted:
        policy_rate_hz = policy_rate_hz or 4.0
    elif isinstance(policy, (str, Path)):
        policy = TeamPolicy(policy)
    layout = policy.layout if isinstance(policy, TeamPolicy) else lift_layout()
    rate = policy.policy_rate_hz if isinstance(policy, TeamPolicy) else policy_rate_hz
    if rate is None:
        raise ValueError("policy_rate_hz is needed for a policy that is not an export folder")
    ticks = policy_steps * tick_ratio(rate, control_rate_hz)
    if env_kwargs is None and isinstance(policy, TeamPolicy):
        env_kwargs = sim_env_kwargs_for(policy)
    backend = SimBackend(control_freq=control_rate_hz, horizon=ticks, seed=seed, env_kwargs=env_kwargs)
    try:
        if scripted:
            policy = ScriptedLiftPolicy(backend.env.model)
        loop, log = build_controller(policy, backend, control_rate_hz=control_rate_hz, interpolate=interpolate,
                                     limits=limits, config=LoopConfig(realtime=realtime),
                                     layout=layout, policy_rate_hz=rate)
        report = loop.run(max_ticks=ticks)
        final = backend.read_state()
    finally:
        backend.close()
    heights = log.column("pot_height") if log.rows else np.array([np.nan])
    forces = [log.column(k) for k in (log.rows[0] if log.rows else {}) if k.startswith("force.")]
    peak_force = float(np.nanmax(np.concatenate(forces))) if forces else float("nan")
    final_h = float(final.extras.get("pot_height", heights[-1]))
    max_h = float(np.nanmax(np.append(heights, final_h)))
    env_stop = bool(final.extras.get("safety_stop", 0.0))
    success = (final_h > success_height) and not env_stop and not report.safe_stopped
    return SimRun(label=label or ("interpolated" if interpolate else "hold"), report=report, log=log,
                  max_pot_height=max_h, final_pot_height=final_h, env_safety_stop=env_stop, success=success,
                  smoothness=log.smoothness(), peak_force_n=peak_force)
