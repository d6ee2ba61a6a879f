"""The fast backend: robosuite's scene compiled into a native MuJoCo model and stepped with no Python
in the substep loop (``mujoco.mj_step(model, data, nstep)`` once per control step).

robosuite stays the source of the scene: the XML is the one robosuite generates for TwoArmLift. Three
edits make it step natively and faster, each checked against robosuite by the parity test:

1. **Actuators.** robosuite's JOINT_VELOCITY controller is a Python PID evaluated every substep,
   ``torque = kp*err + ki*sum(err) + kd*d(err) + qfrc_bias`` clipped at the motor limits. Here each
   arm joint gets two MuJoCo actuators that compute the same law inside ``mj_step``: an
   ``intvelocity`` actuator with gain ``ki / dt`` (its activation integrates the velocity set-point, so
   ``kp_int * (act - q)`` equals ``ki * sum(err)``) and a ``velocity`` actuator with gain ``kp``.
   Gravity is compensated through the actuators (``gravcomp`` on the robot bodies, ``actuatorgravcomp``
   on the arm joints) and the joint's ``actuatorfrcrange`` is robosuite's torque clip. Not reproduced:
   the derivative term (``kd = 0.001 kp`` on a 5-sample average) and the PID's anti-windup, both
   negligible in measured trajectories (parity test), and the Coriolis part of ``qfrc_bias``.
2. **Contacts.** The arm links' geoms (not the grippers') get ``contype = conaffinity = 0``: in the
   lift they never touch anything, and robosuite's own reference run confirms it (parity test counts
   arm-link contacts in robosuite). The floor plane collides only with the pot (a plane is a
   narrow-phase candidate for every geom it may touch, at any distance; the grippers' meshes cannot
   reach the floor). Kept: pot-table/floor, gripper-pot, gripper-gripper, gripper-table and the
   Robotiq linkage's self-contacts, which matter physically.
3. **Visual-only geoms** (``contype = conaffinity = 0``) are removed from the physics model. Frames
   are rendered from a second, unmodified compile of the same XML (see :mod:`.render`).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from sb3_aen.envs.two_arm_lift.grasp import SimState
from sb3_aen.envs.two_arm_lift.physics import (
    PHYSICS,
    GRIPS,
    GripSettings,
    InstabilityDetector,
    PhysicsSettings,
    apply_settings,
)
from sb3_aen.envs.two_arm_lift.robosuite_backend import RobosuiteBackend  # robosuite itself loads when one is built
from sb3_aen.envs.two_arm_lift.scene import POT_BODY, SceneIndex, arm_joint_names
from sb3_aen.envs.two_arm_lift.task import MAX_JOINT_SPEED, substeps_per_control_step

PID_KP_SCALE = 3.0  # robosuite JOINT_VELOCITY kp, multiplied by the motor's torque range
PID_KI_RATIO = 0.005  # robosuite: ki = 0.005 * kp (per substep)
FLOOR_GEOM = "floor"
FLOOR_BIT = 2  # collision bit shared only by the floor and the pot (robosuite's geoms use bit 0)


@dataclass(frozen=True)
class ReferenceScene:
    """What the native backend takes from robosuite: the scene XML and the grasped start state."""

    xml: str
    control_freq: float
    timestep: float  # physics step, s
    grasp_q: np.ndarray  # (2, 6) IK pose, rad
    start_state: SimState  # robosuite's state after closing the grippers
    summed_error: np.ndarray  # (2, 6) robosuite PID integral memory after closing
    gripper_ctrl: np.ndarray  # (2,) robosuite's gripper ctrl after closing (per robot, both fingers)


_REFERENCE_SCENES: dict[float, ReferenceScene] = {}


def reference_scene(control_freq: float = 4) -> ReferenceScene:
    """Build robosuite's TwoArmLift once per process (and frequency), grasp, and cache what we need."""
    key = float(control_freq)
    if key not in _REFERENCE_SCENES:
        ref = RobosuiteBackend(control_freq)
        xml = ref.scene_xml
        gripper_ctrl = []
        for r in (0, 1):
            names = [f"gripper{r}_right_finger_1", f"gripper{r}_right_finger_2"]
            gripper_ctrl.append(float(np.mean([ref.data.ctrl[ref.model.actuator(n).id] for n in names])))
        _REFERENCE_SCENES[key] = ReferenceScene(
            xml=xml,
            control_freq=key,
            timestep=float(ref.model.opt.timestep),
            grasp_q=ref.grasp_q,
            start_state=ref.start_state,
            summed_error=np.array([ref.start_memory.summed_error(r) for r in (0, 1)]),
            gripper_ctrl=np.array(gripper_ctrl),
        )
        ref.close()
    return _REFERENCE_SCENES[key]


@dataclass(frozen=True)
class NativeLayout:
    """Actuator ids in the native model."""

    int_actuators: np.ndarray  # (2, 6) intvelocity actuator ids, same joint order as SceneIndex
    vel_actuators: np.ndarray  # (2, 6) velocity actuator ids
    gripper_actuators: np.ndarray  # (2, 2) gripper actuator ids


def _arm_motor_name(robot: int, joint: int) -> str:
    return f"robot{robot}_torq_j{joint + 1}"


def build_native_model(xml: str, timestep: float, *, prune: bool = True) -> tuple[mujoco.MjModel, NativeLayout]:
    """Compile robosuite's XML with native velocity actuators (and, with ``prune``, fewer contacts/geoms)."""
    spec = mujoco.MjSpec.from_string(xml)
    reference = mujoco.MjModel.from_xml_string(xml)
    for robot in (0, 1):
        for j, joint_name in enumerate(arm_joint_names(robot)):
            motor = spec.actuator(_arm_motor_name(robot, j))
            if motor is None or motor.target != joint_name:
                raise RuntimeError(f"unexpected robosuite actuator layout at {_arm_motor_name(robot, j)}")
            lo, hi = reference.actuator(_arm_motor_name(robot, j)).ctrlrange
            kp = PID_KP_SCALE * (hi - lo)
            ki = PID_KI_RATIO * kp
            spec.delete(motor)
            integral = spec.add_actuator(name=f"robot{robot}_intvel_j{j + 1}", target=joint_name)
            integral.trntype = mujoco.mjtTrn.mjTRN_JOINT
            integral.set_to_intvelocity(kp=ki / timestep)
            integral.actlimited = 1
            integral.actrange = [-4 * np.pi, 4 * np.pi]
            proportional = spec.add_actuator(name=f"robot{robot}_vel_j{j + 1}", target=joint_name)
            proportional.trntype = mujoco.mjtTrn.mjTRN_JOINT
            proportional.set_to_velocity(kv=kp)
            for act in (integral, proportional):
                act.ctrllimited = 1
                act.ctrlrange = [-MAX_JOINT_SPEED, MAX_JOINT_SPEED]
            joint = spec.joint(joint_name)
            joint.actfrclimited = 1
            joint.actfrcrange = [lo, hi]
            joint.actgravcomp = 1
    for body in spec.bodies:
        if body.name.startswith(("robot0_", "robot1_", "gripper0_", "gripper1_")):
            body.gravcomp = 1.0
    if prune:
        _prune(spec, reference)
    model = spec.compile()
    model.opt.timestep = timestep
    layout = NativeLayout(
        int_actuators=np.array([[model.actuator(f"robot{r}_intvel_j{j + 1}").id for j in range(6)] for r in (0, 1)]),
        vel_actuators=np.array([[model.actuator(f"robot{r}_vel_j{j + 1}").id for j in range(6)] for r in (0, 1)]),
        gripper_actuators=np.array(
            [[model.actuator(f"gripper{r}_right_finger_{k}").id for k in (1, 2)] for r in (0, 1)]
        ),
    )
    return model, layout


def _prune(spec: mujoco.MjSpec, reference: mujoco.MjModel) -> None:
    arm_bodies = {
        b for b in range(reference.nbody) if reference.body(b).name.startswith(("robot0_", "robot1_"))
    }
    geoms = list(spec.geoms)
    if len(geoms) != reference.ngeom:
        raise RuntimeError("spec and compiled model disagree on the geoms")
    pot_body = reference.body(POT_BODY).id
    for g, geom in enumerate(geoms):
        # compare with the compiled values: they include defaults inherited from classes
        visual_only = reference.geom_contype[g] == 0 and reference.geom_conaffinity[g] == 0
        if visual_only:
            spec.delete(geom)
        elif reference.geom_bodyid[g] in arm_bodies:
            geom.contype = 0
            geom.conaffinity = 0
        elif reference.geom(g).name == FLOOR_GEOM:
            # a plane is a collision candidate for every geom it may touch, whatever the distance; only
            # the pot can fall that far, so the floor gets its own bit that only the pot's geoms share
            geom.contype = FLOOR_BIT
            geom.conaffinity = FLOOR_BIT
        elif reference.geom_bodyid[g] == pot_body:
            geom.contype = int(reference.geom_contype[g]) | FLOOR_BIT
            geom.conaffinity = int(reference.geom_conaffinity[g]) | FLOOR_BIT


class MujocoBackend:
    """Native MuJoCo stepping of robosuite's scene, from robosuite's grasped start state.

    :param control_freq: policy frequency in Hz.
    :param prune: drop contacts/geoms that cannot matter (see module docstring); ``False`` keeps the
        full scene (slower; used to check the pruning).
    :param physics: integration settings (:mod:`.physics`); the controller's gains stay the reference's.
    :param grip: grip settings (:mod:`.physics`).
    """

    name = "mujoco"

    def __init__(
        self,
        control_freq: float = 4,
        prune: bool = True,
        physics: PhysicsSettings = PHYSICS["reference"],
        grip: GripSettings = GRIPS["reference"],
    ) -> None:
        self.scene = reference_scene(control_freq)
        self.n_substeps = substeps_per_control_step(control_freq, physics.timestep)
        # the gains are built for robosuite's 2 ms PID (its integral is a per-substep sum), then the
        # integration settings are applied: the same action is the same control law on every physics
        self.model, self.layout = _native_model(self.scene.xml, self.scene.timestep, prune, physics, grip)
        self.data = mujoco.MjData(self.model)
        self.index = SceneIndex.from_model(self.model)
        self.detector = InstabilityDetector(self.data)
        self.start_state = self._native_start_state()
        self._ctrl = self.start_state.ctrl.copy()
        self.reset()

    def _native_start_state(self) -> SimState:
        ref = self.scene.start_state
        if self.model.nq != ref.qpos.size or self.model.nv != ref.qvel.size:
            raise RuntimeError("native model and robosuite disagree on the state layout")
        act = np.zeros(self.model.na)
        ctrl = np.zeros(self.model.nu)
        for r in (0, 1):
            q = ref.qpos[self.index.arm_qpos[r]]
            # kp_int * (act - q) = ki * summed_err with kp_int = ki / dt  =>  act = q + dt * summed_err
            act_adr = self.model.actuator_actadr[self.layout.int_actuators[r]]
            act[act_adr] = q + self.scene.timestep * self.scene.summed_error[r]
            ctrl[self.layout.gripper_actuators[r]] = self.scene.gripper_ctrl[r]
        return SimState(
            qpos=ref.qpos.copy(),
            qvel=ref.qvel.copy(),
            act=act,
            ctrl=ctrl,
            qacc_warmstart=ref.qacc_warmstart.copy(),
            time=ref.time,
        )

    @property
    def scene_xml(self) -> str:
        """robosuite's XML this model was compiled from (before the native edits)."""
        return self.scene.xml

    def start_act(self, qpos: np.ndarray) -> np.ndarray:
        """Actuator activations for a start at ``qpos``: the integral actuators keep the nominal start's
        integral memory (``act - q``), so a start that holds still is held the same way."""
        act = self.start_state.act.copy()
        for r in (0, 1):
            act_adr = self.model.actuator_actadr[self.layout.int_actuators[r]]
            q_nominal = self.start_state.qpos[self.index.arm_qpos[r]]
            act[act_adr] = qpos[self.index.arm_qpos[r]] + (self.start_state.act[act_adr] - q_nominal)
        return act

    def reset(self, state: SimState | None = None) -> None:
        """Restore the nominal grasped start, or ``state`` (a perturbed start of :mod:`.starts`)."""
        (state or self.start_state).restore(self.model, self.data)

    def set_arm_velocities(self, arm_velocities: np.ndarray) -> None:
        v = np.asarray(arm_velocities, dtype=float)
        self.data.ctrl[self.layout.int_actuators] = v
        self.data.ctrl[self.layout.vel_actuators] = v

    def step(self, arm_velocities: np.ndarray) -> bool:
        """One control step; ``arm_velocities`` is (2, 6) in rad/s, robot0 first. Returns ``False`` when the
        simulation diverged during it (see :class:`~.physics.InstabilityDetector`)."""
        self.set_arm_velocities(arm_velocities)
        self.detector.arm()
        mujoco.mj_step(self.model, self.data, nstep=self.n_substeps)
        mujoco.mj_kinematics(self.model, self.data)
        return not self.detector.diverged()

    def close(self) -> None:
        pass


_NATIVE_MODELS: dict[tuple, tuple[mujoco.MjModel, NativeLayout]] = {}


def _native_model(
    xml: str, timestep: float, prune: bool, physics: PhysicsSettings, grip: GripSettings
) -> tuple[mujoco.MjModel, NativeLayout]:
    """Compile once per process and settings; envs share the (read-only) model and own their MjData."""
    key = (hash(xml), timestep, prune, physics, grip)
    if key not in _NATIVE_MODELS:
        model, layout = build_native_model(xml, timestep, prune=prune)
        apply_settings(model, physics, grip)
        _NATIVE_MODELS[key] = (model, layout)
    return _NATIVE_MODELS[key]
