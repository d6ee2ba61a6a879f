"""Names and index lookups in robosuite's TwoArmLift scene, shared by both backends.

robosuite names the arms ``robot0_*`` / ``robot1_*`` and their grippers ``gripper0_right_*`` /
``gripper1_right_*``; the pot is ``pot_root`` with handle sites ``pot_handle0`` / ``pot_handle1``.
Both backends compile the same XML, so these names (and the qpos/qvel layout) are the same in both.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from sb3_aen.envs.two_arm_lift.task import ARM_JOINTS

POT_BODY = "pot_root"


def arm_joint_names(robot: int) -> list[str]:
    return [f"robot{robot}_{name}_joint" for name in ARM_JOINTS]


def grip_site_name(robot: int) -> str:
    return f"gripper{robot}_right_grip_site"


def handle_site_name(robot: int) -> str:
    return f"pot_handle{robot}"


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    idx = mujoco.mj_name2id(model, kind, name)
    if idx < 0:
        raise KeyError(f"{name!r} not found in the model")
    return int(idx)


@dataclass(frozen=True)
class SceneIndex:
    """Addresses of the arm joints, grip sites and pot in one compiled model."""

    arm_qpos: np.ndarray  # (2, 6) qpos addresses
    arm_dof: np.ndarray  # (2, 6) dof (qvel) addresses
    arm_joint: np.ndarray  # (2, 6) joint ids
    grip_site: np.ndarray  # (2,) site ids
    handle_site: np.ndarray  # (2,) site ids
    pot_body: int

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> SceneIndex:
        joints = np.array([[_id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in arm_joint_names(r)] for r in (0, 1)])
        return cls(
            arm_qpos=model.jnt_qposadr[joints].copy(),
            arm_dof=model.jnt_dofadr[joints].copy(),
            arm_joint=joints,
            grip_site=np.array([_id(model, mujoco.mjtObj.mjOBJ_SITE, grip_site_name(r)) for r in (0, 1)]),
            handle_site=np.array([_id(model, mujoco.mjtObj.mjOBJ_SITE, handle_site_name(r)) for r in (0, 1)]),
            pot_body=_id(model, mujoco.mjtObj.mjOBJ_BODY, POT_BODY),
        )

    def arm_angles(self, data: mujoco.MjData) -> np.ndarray:
        """(2, 6) joint angles in rad."""
        return data.qpos[self.arm_qpos].copy()

    def pot_height(self, data: mujoco.MjData) -> float:
        return float(data.xpos[self.pot_body, 2])

    def pot_quat(self, data: mujoco.MjData) -> np.ndarray:
        return data.xquat[self.pot_body].copy()

    def gripper_distance(self, data: mujoco.MjData) -> float:
        """Distance (m) between the two grip sites."""
        a, b = data.site_xpos[self.grip_site]
        return float(np.linalg.norm(a - b))
