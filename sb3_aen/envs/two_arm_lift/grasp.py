"""The grasped start: an IK pose with both grippers on the pot handles, and the cached closed-grip state.

Every episode starts with both Robotiq85 grippers clamping the handles. The pose is solved once by
damped-least-squares IK on a scratch ``MjData`` (grip site on the handle site, tool pointing straight
down, fingers closing across the handle bar); robosuite then resets the arms there and the grip command
ramps closed over :data:`CLOSING_STEPS` control steps (robosuite ramps it by 0.2 per policy step).
The full state after closing is cached and restored on every reset, so a reset costs milliseconds.

:class:`SimState` holds everything needed for a bit-identical restore: ``qpos``, ``qvel``, ``act``,
``ctrl``, ``qacc_warmstart`` (without it a restored state differs by ~1e-10, enough for an open-loop
replay to diverge) and the simulation time.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from sb3_aen.envs.two_arm_lift.scene import SceneIndex

CLOSING_STEPS = 5
"""Control steps with the grip command held closed before an episode starts (0.2 per step -> fully closed)."""


@dataclass(frozen=True)
class SimState:
    """A restorable MuJoCo state (copies, never views)."""

    qpos: np.ndarray
    qvel: np.ndarray
    act: np.ndarray
    ctrl: np.ndarray
    qacc_warmstart: np.ndarray
    time: float

    @classmethod
    def capture(cls, data: mujoco.MjData) -> SimState:
        return cls(
            qpos=data.qpos.copy(),
            qvel=data.qvel.copy(),
            act=data.act.copy(),
            ctrl=data.ctrl.copy(),
            qacc_warmstart=data.qacc_warmstart.copy(),
            time=float(data.time),
        )

    def restore(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Write this state into ``data`` and refresh positions (``mj_kinematics``) for reading."""
        data.qpos[:] = self.qpos
        data.qvel[:] = self.qvel
        data.act[:] = self.act
        data.ctrl[:] = self.ctrl
        data.time = self.time
        data.qacc_warmstart[:] = self.qacc_warmstart
        mujoco.mj_kinematics(model, data)


def grip_target_rotation(base_pos: np.ndarray, handle_pos: np.ndarray) -> np.ndarray:
    """Rotation matrix (world frame) of the grip site for a top-down grasp of a handle.

    The site's z axis points straight down and its x axis points horizontally from the robot base
    towards the handle, which makes the Robotiq fingers close across the handle bar (verified by
    robosuite's ``_check_grasp`` after closing).
    """
    x = np.asarray(handle_pos, dtype=float) - np.asarray(base_pos, dtype=float)
    x[2] = 0.0
    x /= np.linalg.norm(x)
    z = np.array([0.0, 0.0, -1.0])
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def solve_grasp_pose(
    model: mujoco.MjModel,
    q_init: np.ndarray,
    qpos0: np.ndarray,
    *,
    robot: int,
    base_pos: np.ndarray | None = None,
    target: tuple[np.ndarray, np.ndarray] | None = None,
    tol: float = 1e-7,
    damping: float = 1e-3,
    max_iter: int = 500,
) -> np.ndarray:
    """Damped-least-squares IK for one arm's 6 joints; returns the joint angles (rad).

    :param model: compiled scene.
    :param q_init: initial guess for the arm's 6 joints.
    :param qpos0: full qpos of the scene at rest (pot on the table); sets where the handle is.
    :param robot: 0 or 1.
    :param base_pos: world position of the robot's base (sets the approach direction of the nominal grasp).
    :param target: ``(position, rotation matrix)`` of the grip site in world frame, instead of the nominal
        grasp of the handle derived from ``base_pos`` (the perturbed starts of :mod:`.starts`).
    :param tol: stop when the position (m) and orientation (rad) errors are both below it.
    :param damping: DLS damping.
    :param max_iter: iteration limit; ``RuntimeError`` if not converged.
    """
    idx = SceneIndex.from_model(model)
    data = mujoco.MjData(model)
    data.qpos[:] = qpos0
    mujoco.mj_kinematics(model, data)
    target_quat = np.empty(4)
    if target is None:
        if base_pos is None:
            raise ValueError("solve_grasp_pose needs base_pos or target")
        target_pos = data.site_xpos[idx.handle_site[robot]].copy()
        target_rot = grip_target_rotation(base_pos, target_pos)
    else:
        target_pos, target_rot = np.asarray(target[0], dtype=float), np.asarray(target[1], dtype=float)
    mujoco.mju_mat2Quat(target_quat, target_rot.ravel())
    qadr, dadr, site = idx.arm_qpos[robot], idx.arm_dof[robot], idx.grip_site[robot]
    data.qpos[qadr] = q_init
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    cur_quat, neg, dq = np.empty(4), np.empty(4), np.empty(4)
    err = np.zeros(6)
    for _ in range(max_iter):
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        err[:3] = target_pos - data.site_xpos[site]
        mujoco.mju_mat2Quat(cur_quat, data.site_xmat[site])
        mujoco.mju_negQuat(neg, cur_quat)
        mujoco.mju_mulQuat(dq, target_quat, neg)
        mujoco.mju_quat2Vel(err[3:], dq, 1.0)
        if np.all(np.abs(err) < tol):
            return data.qpos[qadr].copy()
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        jac = np.vstack([jacp[:, dadr], jacr[:, dadr]])
        step = jac.T @ np.linalg.solve(jac @ jac.T + damping**2 * np.eye(6), err)
        data.qpos[qadr] += step
    raise RuntimeError(f"grasp IK for robot{robot} did not converge (error {np.abs(err).max():.2e})")
