"""The reference backend: robosuite's own TwoArmLift env and its JOINT_VELOCITY controller.

Setup (see ``docs/two_arm_lift.md`` for why): two UR5e, ``env_configuration="opposed"``, the pot fixed
at the table centre (rotated by pi so that handle0 faces robot0), ``initialization_noise=None``,
``hard_reset=False`` (a hard reset recompiles the model), and JOINT_VELOCITY control with input and
output scaled to +-0.04, so that the action *is* the joint velocity in rad/s.

robosuite is imported lazily: ``import sb3_aen.envs`` stays cheap.
"""

from __future__ import annotations

import copy
import logging
import os
from dataclasses import dataclass

import mujoco
import numpy as np

from sb3_aen.envs.two_arm_lift.grasp import CLOSING_STEPS, SimState, solve_grasp_pose
from sb3_aen.envs.two_arm_lift.physics import (
    GRIPS,
    PHYSICS,
    GripSettings,
    InstabilityDetector,
    PhysicsSettings,
    apply_settings,
)
from sb3_aen.envs.two_arm_lift.scene import SceneIndex
from sb3_aen.envs.two_arm_lift.task import MAX_JOINT_SPEED, substeps_per_control_step

TABLE_TOP = np.array((0.0, 0.0, 0.8))
POT_ROTATION = np.pi
ROBOSUITE_TIMESTEP = 0.002


def _import_robosuite():
    # numba (used by robosuite) caches into site-packages unless told otherwise; that may be read-only.
    os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "sb3_aen_numba"))
    # robosuite's import logs five WARNING lines that concern setups we do not use (private macro file,
    # robosuite_models, the GR1 robot's mink IK); they opened every command. Warnings after the import still show.
    previous = logging.root.manager.disable
    logging.disable(logging.WARNING)
    try:
        import robosuite  # heavy: robosuite (~2 s), only for the robosuite backend
    finally:
        logging.disable(previous)
    return robosuite


def controller_config(max_speed: float = MAX_JOINT_SPEED) -> dict:
    """robosuite BASIC composite config: JOINT_VELOCITY arm (input = output = +-max_speed) + GRIP gripper."""
    arm = {
        "type": "JOINT_VELOCITY",
        "input_max": max_speed,
        "input_min": -max_speed,
        "output_max": max_speed,
        "output_min": -max_speed,
        "kp": 3.0,
        "velocity_limits": [-1, 1],
        "interpolation": None,
        "ramp_ratio": 0.2,
        "gripper": {"type": "GRIP"},
    }
    return {"type": "BASIC", "body_parts": {"right": arm}}


def make_robosuite_env(control_freq: float = 4, offscreen: bool = False):
    """Build robosuite's TwoArmLift the way this task uses it (episode bookkeeping is ours)."""
    robosuite = _import_robosuite()
    from robosuite.utils.placement_samplers import UniformRandomSampler  # heavy: robosuite (see _import_robosuite)

    placement = UniformRandomSampler(
        name="FixedPotPlacement",
        x_range=[0.0, 0.0],
        y_range=[0.0, 0.0],
        rotation=POT_ROTATION,
        ensure_object_boundary_in_range=False,
        ensure_valid_placement=False,
        reference_pos=TABLE_TOP,
    )
    config = controller_config()
    return robosuite.make(
        "TwoArmLift",
        robots=["UR5e", "UR5e"],
        env_configuration="opposed",
        controller_configs=[copy.deepcopy(config), copy.deepcopy(config)],
        control_freq=control_freq,
        horizon=10**9,
        ignore_done=True,  # horizon and termination are handled by the task
        hard_reset=False,
        initialization_noise=None,
        placement_initializer=placement,
        has_renderer=False,
        has_offscreen_renderer=offscreen,
        use_camera_obs=False,
        use_object_obs=True,
        reward_shaping=False,
    )


_SNAPSHOT_TYPES = (np.ndarray, np.generic, float, int, bool, str, type(None), list, tuple)


def _snapshot(obj) -> dict:
    """Copies of an object's plain-data attributes (arrays, numbers, robosuite RingBuffers)."""
    from robosuite.utils.buffers import RingBuffer  # heavy: robosuite (see _import_robosuite)

    return {
        key: copy.deepcopy(value)
        for key, value in vars(obj).items()
        if key != "sim" and (isinstance(value, _SNAPSHOT_TYPES) or isinstance(value, RingBuffer))
    }


def _restore(obj, snapshot: dict) -> None:
    for key, value in snapshot.items():
        setattr(obj, key, copy.deepcopy(value))


@dataclass(frozen=True)
class ControllerMemory:
    """robosuite's per-robot controller state (PID sums, goals, gripper ramp) after closing."""

    parts: tuple[dict, ...]  # per robot: {part name: attribute snapshot}
    grippers: tuple[np.ndarray, ...]  # per robot: gripper model's current_action

    @classmethod
    def capture(cls, env) -> ControllerMemory:
        return cls(
            parts=tuple({name: _snapshot(c) for name, c in r.part_controllers.items()} for r in env.robots),
            grippers=tuple(np.array(r.gripper["right"].current_action, dtype=float) for r in env.robots),
        )

    def restore(self, env) -> None:
        for robot, parts, grip in zip(env.robots, self.parts, self.grippers):
            for name, snapshot in parts.items():
                _restore(robot.part_controllers[name], snapshot)
            robot.gripper["right"].current_action = grip.copy()

    def summed_error(self, robot: int) -> np.ndarray:
        """The JOINT_VELOCITY PID's integral memory (sum over substeps of the velocity error, rad/s)."""
        return np.array(self.parts[robot]["right"]["summed_err"], dtype=float)


_GRASP_POSE: dict[str, np.ndarray] = {}


def grasp_pose(env) -> np.ndarray:
    """(2, 6) IK grasp pose for both arms, solved once per process on this scene and cached."""
    if "q" not in _GRASP_POSE:
        model = env.sim.model._model
        qpos0 = env.sim.data._data.qpos.copy()  # after a reset: pot resting on the table
        poses = []
        for robot, rs_robot in enumerate(env.robots):
            base = env.sim.data._data.xpos[model.body(rs_robot.robot_model.root_body).id]
            poses.append(solve_grasp_pose(model, np.array(rs_robot.init_qpos), qpos0, robot=robot, base_pos=base))
        _GRASP_POSE["q"] = np.array(poses)
    return _GRASP_POSE["q"].copy()


class RobosuiteBackend:
    """robosuite's TwoArmLift stepped through ``env.step`` (the reference physics and controller).

    :param control_freq: policy frequency in Hz.
    :param offscreen: ask robosuite for an offscreen renderer (not needed: frames are rendered from the
        MuJoCo model directly, see :mod:`sb3_aen.envs.two_arm_lift.render`).
    :param physics: only the reference integration: robosuite's Python PID sums its error once per 2 ms
        substep, so another timestep would be another controller (the native backend keeps the gains).
    :param grip: grip settings (:mod:`.physics`), written into robosuite's model before the grippers close.
    """

    name = "robosuite"

    def __init__(
        self,
        control_freq: float = 4,
        offscreen: bool = False,
        physics: PhysicsSettings = PHYSICS["reference"],
        grip: GripSettings = GRIPS["reference"],
    ) -> None:
        if physics != PHYSICS["reference"]:
            raise ValueError("the robosuite backend runs the reference physics only (its Python PID integrates per "
                             "2 ms substep); use backend='mujoco' for physics='fast'")
        self.n_substeps = substeps_per_control_step(control_freq, ROBOSUITE_TIMESTEP)
        self.env = make_robosuite_env(control_freq, offscreen=offscreen)
        if int(self.env.control_timestep / self.env.model_timestep) != self.n_substeps:
            raise ValueError(f"robosuite would run a different number of substeps at control_freq={control_freq}")
        self.model: mujoco.MjModel = self.env.sim.model._model
        self.data: mujoco.MjData = self.env.sim.data._data
        self.index = SceneIndex.from_model(self.model)
        apply_settings(self.model, physics, grip)
        self.detector = InstabilityDetector(self.data)
        self.env.reset()
        self.grasp_q = grasp_pose(self.env)
        for robot, q in zip(self.env.robots, self.grasp_q):
            robot.init_qpos = q.copy()
        self.env.reset()
        close = self._action(np.zeros((2, 6)))
        for _ in range(CLOSING_STEPS):
            self.env.step(close)
        mujoco.mj_kinematics(self.model, self.data)
        self.start_state = SimState.capture(self.data)
        self.start_memory = ControllerMemory.capture(self.env)
        self._start_timestep = self.env.timestep
        self._start_cur_time = self.env.cur_time

    @staticmethod
    def _action(arm_velocities: np.ndarray) -> np.ndarray:
        """robosuite's flat action: [robot0 6 joint velocities, grip, robot1 6 joint velocities, grip]."""
        v = np.asarray(arm_velocities, dtype=float)
        return np.concatenate([v[0], [1.0], v[1], [1.0]])

    @property
    def scene_xml(self) -> str:
        """The XML robosuite compiled this scene from."""
        xml = self.env.model.get_xml()
        for processor in getattr(self.env, "_xml_processors", []):
            xml = processor(xml)
        return xml

    def reset(self, state: SimState | None = None) -> None:
        if state is not None:
            raise ValueError("the robosuite backend replays the nominal start only (perturbed starts: backend='mujoco')")
        self.start_state.restore(self.model, self.data)
        self.start_memory.restore(self.env)
        self.env.timestep = self._start_timestep
        self.env.cur_time = self._start_cur_time
        self.env.done = False

    def step(self, arm_velocities: np.ndarray) -> bool:
        """One control step; ``arm_velocities`` is (2, 6) in rad/s, robot0 first. Returns ``False`` when the
        simulation diverged during it."""
        self.detector.arm()
        self.env.step(self._action(arm_velocities))
        mujoco.mj_kinematics(self.model, self.data)
        return not self.detector.diverged()

    def close(self) -> None:
        self.env.close()
