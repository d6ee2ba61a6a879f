"""The two-arm lift task: one definition of reward, termination and success shared by both backends.

Units used throughout:

- heights and distances in metres (world frame; the table top is at z = 0.80 m, the pot's body
  origin rests at z = 0.87 m at the start of every episode);
- tilt in radians: the angle between the pot's z axis and the world's z axis (0 when level);
- actions in rad/s (joint velocities).

Reward (shared by both agents, every control step)::

    r_height = height_weight * (pot_height - height_offset)          # per metre
    r_angle  = -angle_weight * tilt                                   # per radian
    r        = r_height + r_angle

With the defaults (``height_weight=1``, ``height_offset=0``) ``r_height`` is the pot's absolute height,
about 0.87 per step at the start. That makes staying alive worth more than ending early: holding
still for 200 steps returns ~174, while an episode ended by the safety limit after k steps returns at
most ~1.5 k. A height term that is zero at the start (``height_offset=0.87``) with no cost for ending
early teaches TD3 to trip the safety limit within 3 steps (measured, see ``docs/two_arm_lift.md``).

Termination: ``|d_t - d_0| > delta`` where ``d_t`` is the distance between the two grippers' grip
sites and ``d_0`` its value in the grasped start state (the paper's safety limit; ``safety_stop`` in
``infos``). Truncation: ``horizon`` control steps. Success: at the end of an episode, the pot's height
is above ``success_height`` and the episode was not ended by the safety limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sb3_aen.envs.two_arm_lift.physics import resolve_grip, resolve_physics, resolve_randomize

AGENTS: tuple[str, str] = ("left", "right")
"""Agent names. ``"left"`` is robosuite's ``robot0`` (the paper's first arm), ``"right"`` is ``robot1``."""

ARM_JOINTS: tuple[str, ...] = (
    "shoulder_pan",
    "shoulder_lift",
    "elbow",
    "wrist_1",
    "wrist_2",
    "wrist_3",
)
"""The six UR5e joints in observation order."""

ACTUATED_JOINTS: tuple[int, int, int] = (1, 2, 3)
"""Indices into :data:`ARM_JOINTS` of the joints the agents drive (shoulder_lift, elbow, wrist_1).

Their axes are parallel and horizontal, so each gripper moves in a vertical plane. The other three
joints are commanded to zero velocity (held)."""

MAX_JOINT_SPEED = 0.04
"""Action bound in rad/s (the paper's +-0.04)."""

BACKENDS: tuple[str, str] = ("mujoco", "robosuite")

SHARED_FEATURES: dict[str, str] = {
    "height": "pot height (m, world z)",
    "tilt": "pot tilt (rad)",
    "gap": "(d_t - d_0) / delta: signed gripper-distance change as a fraction of the safety limit "
    "(|gap| > 1 ends the episode)",
}
"""Shared features an env can expose; ``shared_features=True`` means ``("height", "tilt")`` (the paper's).

``gap`` is observable without communication (each arm knows both arms' joint angles and base poses, so
forward kinematics gives the gripper distance); it lets the critic see how close the safety limit is."""


def resolve_shared_features(value: object) -> tuple[str, ...]:
    """``False``/``None`` -> (); ``True`` -> (height, tilt); a list or ``"height,tilt,gap"`` -> those names."""
    if value is None or value is False:
        return ()
    if value is True:
        return ("height", "tilt")
    names = [v.strip() for v in value.split(",")] if isinstance(value, str) else list(value)  # type: ignore[call-overload]
    unknown = [n for n in names if n not in SHARED_FEATURES]
    if unknown or not names:
        raise ValueError(f"shared_features: unknown feature(s) {unknown}; choose from {list(SHARED_FEATURES)}, or True/False")
    if len(set(names)) != len(names):
        raise ValueError(f"shared_features lists a feature twice: {names}")
    return tuple(names)


@dataclass
class TwoArmLiftConfig:
    """Everything that defines the task, validated on construction.

    :param backend: ``"mujoco"`` (native MuJoCo stepping, the default) or ``"robosuite"`` (the reference).
    :param horizon: control steps per episode (the grasp-closing steps are not counted).
    :param control_freq: policy steps per second (Hz); must divide the 2 ms physics step evenly.
    :param delta: safety limit in metres on ``|d_t - d_0|``; the episode terminates when exceeded.
    :param force_limit: handle-force limit in newtons, or ``None`` (the default: the paper's task, no force limit).
        The episode terminates (``force_stop``) when either gripper's contact force on its pot handle
        (``handle_force_norm``, :mod:`sb3_aen.envs.two_arm_lift.forces`) exceeds it: the distance limit bounds
        pulling but not squeezing (docs/results/handle_force.md).
    :param shared_features: ``True`` exposes the pot's height (m) and tilt (rad) as shared features; a list
        (or comma-separated string) picks from :data:`SHARED_FEATURES` (``height``, ``tilt``, ``gap``).
    :param success_height: pot height (m, world z) to count an episode as a success.
    :param height_weight: reward per metre of pot height.
    :param height_offset: height (m) subtracted before weighting; 0 makes ``r_height`` the absolute height.
    :param angle_weight: penalty per radian of tilt.
    :param termination_penalty: subtracted from the reward of the step on which the safety limit (or the force
        limit) trips.
    :param gap_weight: penalty per step on the used safety margin ``|d_t - d_0| / delta`` (0 to 1 before the
        limit trips). 0, the default, is the paper's reward; > 0 tells every agent, before the limit ends the
        episode, that the grippers' gap is drifting (a shaped variant: docs/RESULTS.md, the gap term).
    :param render_mode: ``None`` or ``"rgb_array"``.
    :param render_width: frame width in pixels.
    :param render_height: frame height in pixels.
    :param camera: camera name in robosuite's scene (``"frontview"``, ``"agentview"``, ``"birdview"``, ...).
    :param physics: ``"reference"`` (robosuite's 2 ms Euler) or ``"fast"`` (10 ms implicitfast; native
        backend only); see :mod:`sb3_aen.envs.two_arm_lift.physics`.
    :param grip: ``"reference"`` (robosuite's contacts) or ``"holding"`` (adds MuJoCo's noslip pass).
    :param init_noise: scale of the perturbed starts (0: the nominal start every episode; 1: the documented
        ranges of :mod:`sb3_aen.envs.two_arm_lift.starts`); ``reset(seed=s)`` picks start ``s`` of the bank.
    :param start_bank: which bank of perturbed starts: ``"train"`` (the one training and the judges use) or
        ``"eval"`` (drawn apart, never a training start: the periodic evaluation's, ``--eval-starts``).
    :param randomize: per-episode domain randomization, e.g. ``{"mass": (0.8, 1.2), "friction": (0.7, 1.3)}``
        (scales of the pot's nominal mass and friction); ``None``: off.
    :param seed: seeds the start and randomization draws of unseeded resets (and the spaces).
    """

    backend: str = "mujoco"
    horizon: int = 200
    control_freq: float = 4
    delta: float = 0.02
    force_limit: float | None = None
    shared_features: bool | tuple[str, ...] | list[str] | str = False
    success_height: float = 1.3
    height_weight: float = 1.0
    height_offset: float = 0.0
    angle_weight: float = 1.0
    termination_penalty: float = 0.0
    gap_weight: float = 0.0
    render_mode: str | None = None
    render_width: int = 480
    render_height: int = 480
    camera: str = "frontview"
    physics: str = "reference"
    grip: str = "reference"
    init_noise: float = 0.0
    start_bank: str = "train"
    randomize: dict | None = None
    seed: int | None = None
    extra: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"unknown backend {self.backend!r}; choose one of {BACKENDS}")
        self.horizon = _whole_number("horizon", self.horizon)
        self.control_freq = _real_number("control_freq", self.control_freq)
        if not MIN_CONTROL_FREQ <= self.control_freq <= MAX_CONTROL_FREQ:
            raise ValueError(f"control_freq must be between {MIN_CONTROL_FREQ} and {MAX_CONTROL_FREQ} Hz, "
                             f"got {self.control_freq!r}")
        self.delta = validate_delta(self.delta)
        self.force_limit = validate_force_limit(self.force_limit)
        self.shared_feature_names = resolve_shared_features(self.shared_features)
        if self.render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {self.render_mode!r}")
        self.render_width = _whole_number("render_width", self.render_width)
        self.render_height = _whole_number("render_height", self.render_height)
        if not isinstance(self.camera, str):
            raise ValueError(f"camera must be a camera name (str), got {self.camera!r}")
        for name in ("success_height", "height_weight", "height_offset", "angle_weight", "termination_penalty"):
            setattr(self, name, _real_number(name, getattr(self, name), positive=False))
        self.gap_weight = _real_number("gap_weight", self.gap_weight, positive=False)
        if self.gap_weight < 0:
            raise ValueError(f"gap_weight must be >= 0 (a penalty on the gap's drift), got {self.gap_weight!r}")
        self._check_physics_and_starts()
        if self.extra:
            raise ValueError(f"unknown arguments: {sorted(self.extra)}")

    def _check_physics_and_starts(self) -> None:
        self.physics_settings = resolve_physics(self.physics)
        self.grip_settings = resolve_grip(self.grip)
        if self.backend == "robosuite" and self.physics != "reference":
            raise ValueError("the robosuite backend runs physics='reference' only (its Python PID integrates per "
                             "2 ms substep); use backend='mujoco' for physics='fast'")
        if isinstance(self.init_noise, bool) or not isinstance(self.init_noise, (int, float, np.number)):
            raise ValueError(f"init_noise must be a number >= 0, got {self.init_noise!r}")
        if not (math.isfinite(self.init_noise) and self.init_noise >= 0):
            raise ValueError(f"init_noise must be a finite number >= 0, got {self.init_noise!r}")
        self.init_noise = float(self.init_noise)
        if self.start_bank not in START_BANKS:
            raise ValueError(f"start_bank must be one of {', '.join(START_BANKS)}, got {self.start_bank!r}")
        if self.init_noise > 0 and self.backend == "robosuite":
            raise ValueError("perturbed starts (init_noise > 0) need backend='mujoco'; the robosuite backend "
                             "replays the nominal start")
        self.randomize_ranges = resolve_randomize(self.randomize)
        # refuse a frequency that gives no whole number of physics steps now, not after building the scene
        substeps_per_control_step(self.control_freq, self.physics_settings.timestep)


START_BANKS = {"train": 20261215, "eval": 20261224}
"""The banks of perturbed starts, by name, with the seed their draws come from (:mod:`.starts`). ``"train"``: the
bank training episodes and the judges (``evaluate --starts``) use; ``"eval"``: drawn from another seed, so none of
its starts is a training start (the periodic evaluation's, :mod:`sb3_aen.workflows.holding_eval`)."""

MIN_CONTROL_FREQ = 0.5  # Hz: a 2 s control period; slower would be thousands of substeps per action
MAX_CONTROL_FREQ = 500.0  # Hz: one 2 ms physics step per action


def _real_number(name: str, value: object, positive: bool = True) -> float:
    """``value`` as a finite float (``> 0`` when ``positive``); bools and strings are refused, not converted."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r} ({type(value).__name__})")
    value = float(value)
    if not math.isfinite(value) or (positive and value <= 0):
        raise ValueError(f"{name} must be a finite number{' > 0' if positive else ''}, got {value!r}")
    return value


def _whole_number(name: str, value: object) -> int:
    """``value`` as an int >= 1 (a float like 200.0 is accepted; 1.5, inf, bools and strings are not)."""
    number = _real_number(name, value)
    if number != int(number):
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(number)


def validate_delta(value: float) -> float:
    """Return ``value`` as a float, or raise ``ValueError`` unless it is a finite number > 0."""
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"delta must be a number > 0 (metres), got {value!r}")
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"delta must be a number > 0 (metres), got {value!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"delta must be a finite number > 0 (metres), got {value!r}")
    return value


def validate_force_limit(value: float | None) -> float | None:
    """Return ``value`` as a float (or None: no force limit), or raise ``ValueError`` unless it is a finite number > 0."""
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"force_limit must be a number > 0 (newtons) or None, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"force_limit must be a finite number > 0 (newtons) or None, got {value!r}")
    return value


def substeps_per_control_step(control_freq: float, timestep: float) -> int:
    """Physics steps per control step; refuse frequencies that do not divide the physics step evenly.

    robosuite floors ``control_timestep / model_timestep``, which silently changes the control period
    for frequencies such as 3 Hz (166.67 substeps of 2 ms); we raise instead.
    """
    ratio = 1.0 / (control_freq * timestep)
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-6:
        raise ValueError(
            f"control_freq={control_freq} Hz gives {ratio:.3f} physics steps of {timestep * 1e3:g} ms per "
            "control step; choose a frequency that gives a whole number (e.g. 4, 5, 10, 20, 25)"
        )
    return int(n)


def tilt_from_quat(quat_wxyz: np.ndarray) -> float:
    """Angle (rad) between the body's z axis and world z, from a MuJoCo (w, x, y, z) quaternion."""
    w, x, y, z = (float(v) for v in quat_wxyz)
    norm2 = w * w + x * x + y * y + z * z
    # R[2, 2] of the rotation matrix of a (possibly unnormalised) quaternion
    cos_tilt = 1.0 - 2.0 * (x * x + y * y) / norm2
    return float(math.acos(min(1.0, max(-1.0, cos_tilt))))


@dataclass(frozen=True)
class StepOutcome:
    """Reward terms and episode flags for one control step."""

    reward: float
    r_height: float
    r_angle: float
    r_gap: float
    terminated: bool
    truncated: bool
    safety_stop: bool
    is_success: bool | None  # None while the episode continues
    force_stop: bool = False


def evaluate_step(
    cfg: TwoArmLiftConfig,
    *,
    pot_height: float,
    tilt: float,
    gripper_dist_dev: float,
    step: int,
    handle_force: float = 0.0,
) -> StepOutcome:
    """The task definition: reward, termination (safety limit, force limit), truncation (horizon) and success.

    :param cfg: task configuration (weights, delta, horizon, success height).
    :param pot_height: pot height in metres (world z of the pot body).
    :param tilt: pot tilt in radians.
    :param gripper_dist_dev: ``|d_t - d_0|`` in metres.
    :param step: number of control steps taken in this episode, including this one.
    :param handle_force: the larger of the two grippers' handle forces (N); a non-finite one trips any force limit.
    """
    r_height = cfg.height_weight * (pot_height - cfg.height_offset)
    r_angle = -cfg.angle_weight * tilt
    # the margin used, capped at the limit: the step that trips it pays termination_penalty on top
    r_gap = -cfg.gap_weight * min(gripper_dist_dev / cfg.delta, 1.0)
    safety_stop = bool(gripper_dist_dev > cfg.delta)
    # "not <=" so that a NaN force trips the limit
    force_stop = cfg.force_limit is not None and not bool(handle_force <= cfg.force_limit)
    terminated = safety_stop or force_stop
    truncated = (not terminated) and step >= cfg.horizon
    reward = r_height + r_angle + r_gap - (cfg.termination_penalty if terminated else 0.0)
    is_success = None
    if terminated:
        is_success = False
    elif truncated:
        is_success = bool(pot_height > cfg.success_height)
    return StepOutcome(
        reward=float(reward),
        r_height=float(r_height),
        r_angle=float(r_angle),
        r_gap=float(r_gap),
        terminated=terminated,
        truncated=bool(truncated),
        safety_stop=safety_stop,
        is_success=is_success,
        force_stop=force_stop,
    )
