"""Physics and grip settings of the two-arm lift, and the detector of a simulation that blew up.

``physics=`` picks how the scene is integrated, ``grip=`` how firmly the grippers hold the handles. Both are
applied to the compiled model (``model.opt`` and a few per-dof / per-geom fields), so one task definition
runs on every combination; measurements behind each choice are in ``docs/two_arm_lift.md``
(``python benchmarks/bench_env.py`` and ``python benchmarks/probe_grip.py`` reproduce them).

- ``"reference"``: robosuite's own integration (2 ms Euler, 125 substeps per 4 Hz control step). The
  robosuite backend and the native backend agree on it within the parity test's tolerance.
- ``"fast"``: a coarser step with MuJoCo's ``implicitfast`` integrator (the velocity actuators' damping is
  integrated implicitly, which explicit Euler cannot do at this step: the wrist's ``kv dt / I`` exceeds 2) and
  armature on the Robotiq linkage's joints (its links weigh 16-31 g with inertias of ~1e-5 kg m^2 and no
  armature: at a coarse step the stiff gripper servo on them is what blows up). MuJoCo's ``refsafe`` is off, so
  the gripper pads keep robosuite's 10 ms contact time constant (with it on, a 10 ms step doubles the pads' time
  constant and the grippers press 2.5x harder on the handles: policies trained that way squeezed the pot and
  dropped it on the reference physics, ``docs/results/pot_drops.md``). The controller's gains stay those of the
  reference (the integral gain is robosuite's per-2-ms-substep sum), so the same action means the same control
  law on every physics.

Grips:

- ``"reference"``: robosuite's contact model as compiled (elliptic cones, impratio 20, no noslip pass).
- ``"holding"``: adds MuJoCo's noslip post-processing (``noslip_iterations``), which removes the slow
  creep of the handle through the fingers under load: the scripted lift then keeps a pot of several times
  the nominal mass (``docs/results/grip_margin.md``, ``benchmarks/probe_grip.py``).

A step is *unstable* when MuJoCo raised one of its divergence warnings during it (``BADQACC``: the
accelerations were not finite and MuJoCo reset the simulation; ``BADQPOS`` / ``BADQVEL``) or the state it
left is not finite. :class:`InstabilityDetector` reads MuJoCo's own warning counters, which cost nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

REFERENCE_TIMESTEP = 0.002  # robosuite's SIMULATION_TIMESTEP (s)


@dataclass(frozen=True)
class PhysicsSettings:
    """How the scene is integrated.

    :param timestep: physics step (s); the control period must be a whole number of them.
    :param integrator: MuJoCo integrator name (``"Euler"``, ``"implicitfast"``, ``"implicit"``, ``"RK4"``).
    :param gripper_armature: armature (kg m^2) added to every Robotiq joint; ``0`` keeps robosuite's.
    :param iterations: constraint-solver iterations; ``None`` keeps the scene's (100).
    :param keep_contact_stiffness: turn off MuJoCo's ``refsafe`` (which raises every constraint's time constant to
        at least two timesteps), so that contacts keep robosuite's time constants (10 ms on the gripper pads) at a
        coarse step; with it on, a 10 ms step softens the pads and the grippers squeeze 2.5x harder.
    """

    timestep: float
    integrator: str
    gripper_armature: float = 0.0
    iterations: int | None = None
    keep_contact_stiffness: bool = False


@dataclass(frozen=True)
class GripSettings:
    """How the grippers hold: MuJoCo's noslip pass and a friction scale on the finger pads and the handles.

    :param noslip_iterations: ``model.opt.noslip_iterations`` (0: off, robosuite's default).
    :param friction_scale: multiplies the sliding friction of the gripper geoms (1: robosuite's).
    """

    noslip_iterations: int = 0
    friction_scale: float = 1.0


PHYSICS: dict[str, PhysicsSettings] = {
    "reference": PhysicsSettings(timestep=REFERENCE_TIMESTEP, integrator="Euler"),
    "fast": PhysicsSettings(timestep=0.01, integrator="implicitfast", gripper_armature=0.01, keep_contact_stiffness=True),
}
"""Named physics settings (``physics=`` of the env)."""

GRIPS: dict[str, GripSettings] = {
    "reference": GripSettings(),
    "holding": GripSettings(noslip_iterations=5),
}
"""Named grip settings (``grip=`` of the env)."""

_INTEGRATORS = {
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}
_DIVERGENCE_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
)


def resolve_physics(value: str | PhysicsSettings) -> PhysicsSettings:
    """A name of :data:`PHYSICS` (or settings) -> settings; ``ValueError`` naming the choices otherwise."""
    if isinstance(value, PhysicsSettings):
        settings = value
    elif isinstance(value, str) and value in PHYSICS:
        return PHYSICS[value]
    else:
        raise ValueError(f"unknown physics {value!r}; choose one of {list(PHYSICS)}")
    if settings.integrator not in _INTEGRATORS:
        raise ValueError(f"unknown integrator {settings.integrator!r}; choose one of {list(_INTEGRATORS)}")
    if not (np.isfinite(settings.timestep) and settings.timestep > 0):
        raise ValueError(f"physics timestep must be a finite number > 0 (s), got {settings.timestep!r}")
    if not (np.isfinite(settings.gripper_armature) and settings.gripper_armature >= 0):
        raise ValueError(f"gripper_armature must be >= 0, got {settings.gripper_armature!r}")
    return settings


def resolve_grip(value: str | GripSettings) -> GripSettings:
    """A name of :data:`GRIPS` (or settings) -> settings; ``ValueError`` naming the choices otherwise."""
    if isinstance(value, GripSettings):
        settings = value
    elif isinstance(value, str) and value in GRIPS:
        return GRIPS[value]
    else:
        raise ValueError(f"unknown grip {value!r}; choose one of {list(GRIPS)}")
    if int(settings.noslip_iterations) != settings.noslip_iterations or settings.noslip_iterations < 0:
        raise ValueError(f"noslip_iterations must be an integer >= 0, got {settings.noslip_iterations!r}")
    if not (np.isfinite(settings.friction_scale) and settings.friction_scale > 0):
        raise ValueError(f"friction_scale must be a finite number > 0, got {settings.friction_scale!r}")
    return settings


def gripper_dofs(model: mujoco.MjModel) -> np.ndarray:
    """dof addresses of both Robotiq grippers' joints."""
    joints = [j for j in range(model.njnt) if model.joint(j).name.startswith(("gripper0_", "gripper1_"))]
    return model.jnt_dofadr[joints]


def gripper_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Ids of both grippers' colliding geoms."""
    return np.array([g for g in range(model.ngeom) if model.geom(g).name.startswith(("gripper0_", "gripper1_"))
                     and (model.geom_contype[g] or model.geom_conaffinity[g])], dtype=int)


def apply_settings(model: mujoco.MjModel, physics: PhysicsSettings, grip: GripSettings) -> None:
    """Write ``physics`` and ``grip`` into ``model`` (in place; call on a model compiled with the defaults)."""
    model.opt.timestep = physics.timestep
    model.opt.integrator = _INTEGRATORS[physics.integrator]
    if physics.iterations is not None:
        model.opt.iterations = int(physics.iterations)
    if physics.gripper_armature:
        model.dof_armature[gripper_dofs(model)] += physics.gripper_armature
    if physics.keep_contact_stiffness:
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_REFSAFE
    model.opt.noslip_iterations = int(grip.noslip_iterations)
    if grip.friction_scale != 1.0:
        model.geom_friction[gripper_geoms(model), 0] *= grip.friction_scale


class InstabilityDetector:
    """Tells whether the last physics step diverged (MuJoCo's warnings or a non-finite state).

    Call :meth:`arm` before a control step and :meth:`diverged` after it.
    """

    def __init__(self, data: mujoco.MjData) -> None:
        self.data = data
        self._counts = self._read()

    def _read(self) -> tuple[int, ...]:
        return tuple(int(self.data.warning[w].number) for w in _DIVERGENCE_WARNINGS)

    def arm(self) -> None:
        self._counts = self._read()

    def diverged(self) -> bool:
        if self._read() != self._counts:
            return True
        d = self.data
        return not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)) and np.all(np.isfinite(d.act)))


RANDOMIZABLE = {"mass": "pot mass scale", "friction": "pot sliding-friction scale"}
"""Keys of ``randomize=``: each maps to a ``(low, high)`` range of a scale drawn per episode."""


def resolve_randomize(value: object) -> dict[str, tuple[float, float]]:
    """``None`` / ``{}`` -> no randomization; ``{"mass": (0.8, 1.2), "friction": (0.7, 1.3)}`` -> validated ranges.

    A range is two finite scales ``0 < low <= high`` (``low == high`` fixes the scale, e.g. a heavier pot)."""
    if value is None or value is False or value == {}:
        return {}
    if not isinstance(value, dict):
        raise ValueError(f"randomize must be a dict like {{'mass': (0.8, 1.2), 'friction': (0.7, 1.3)}}, got {value!r}")
    out: dict[str, tuple[float, float]] = {}
    for key, bounds in value.items():
        if key not in RANDOMIZABLE:
            raise ValueError(f"randomize: unknown key {key!r}; choose from {list(RANDOMIZABLE)}")
        # a pair of numbers only: a string is a sequence too ("12" would read as (1, 2)), and True is an int
        pair = isinstance(bounds, (list, tuple, np.ndarray)) and len(bounds) == 2 and all(
            isinstance(b, (int, float, np.integer, np.floating)) and not isinstance(b, (bool, np.bool_)) for b in bounds)
        if not pair:
            raise ValueError(f"randomize[{key!r}] must be a (low, high) pair of scales, got {bounds!r}")
        low, high = (float(b) for b in bounds)
        if not (np.isfinite(low) and np.isfinite(high)):
            raise ValueError(f"randomize[{key!r}] must be finite, got {bounds!r}")
        if low > high:
            raise ValueError(f"randomize[{key!r}] is an empty range: low {low} > high {high}")
        if low <= 0:
            raise ValueError(f"randomize[{key!r}] must be scales > 0 (a {RANDOMIZABLE[key]} <= 0 is not physical), "
                             f"got {bounds!r}")
        out[key] = (low, high)
    return out


class PotProperties:
    """The pot's nominal mass, inertia and friction in a model, and scaling them per episode."""

    def __init__(self, model: mujoco.MjModel, pot_body: int) -> None:
        self.model = model
        self.body = pot_body
        self.geoms = np.flatnonzero(model.geom_bodyid == pot_body)
        self.mass = float(model.body_mass[pot_body])
        self.inertia = model.body_inertia[pot_body].copy()
        self.friction = model.geom_friction[self.geoms, 0].copy()

    def scale(self, mass: float = 1.0, friction: float = 1.0) -> None:
        self.model.body_mass[self.body] = self.mass * mass
        self.model.body_inertia[self.body] = self.inertia * mass
        self.model.geom_friction[self.geoms, 0] = self.friction * friction
