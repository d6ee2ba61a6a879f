"""A scripted reference lift: proof that the task is solvable within the action limits.

Each arm, from its own 6 joint angles only (the agents' observations), moves its grip site straight
up while holding the grip site's horizontal position and orientation: a resolved-rate controller on
the three actuated joints (shoulder_lift, elbow, wrist_1), whose axes are parallel, so the gripper
moves in a vertical plane. The joint-velocity command is scaled as a whole so that no joint exceeds
``max_speed`` (which keeps the direction of motion, hence the gripper distance, intact). Both arms
run the same law; the opposed scene is mirror-symmetric, so the distance between the grippers stays
at its start value and the pot stays level.

Kinematics come from the scene's MuJoCo model on a scratch ``MjData``; nothing is read from the
simulation state the agents do not observe.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import mujoco
import numpy as np

from sb3_aen.envs.two_arm_lift.scene import SceneIndex
from sb3_aen.envs.two_arm_lift.task import ACTUATED_JOINTS, AGENTS, MAX_JOINT_SPEED


class ScriptedLift:
    """Resolved-rate vertical lift for both arms.

    :param model: a compiled model of the scene (``env.unwrapped.model`` works for both backends).
    :param lift: how far (m) to raise the grip sites before holding still.
    :param max_speed: largest joint speed commanded (rad/s), below the action bound 0.04.
    :param climb_speed: requested vertical speed (m/s); the joint-speed cap usually binds first.
    :param position_gain: 1/s, feedback on the grip site's horizontal drift.
    :param orientation_gain: 1/s, feedback on the grip site's rotation away from its start.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        *,
        lift: float = 0.52,
        max_speed: float = 0.038,
        climb_speed: float = 0.05,
        position_gain: float = 2.0,
        orientation_gain: float = 2.0,
    ) -> None:
        if not 0 < max_speed <= MAX_JOINT_SPEED:
            raise ValueError(f"max_speed must be in (0, {MAX_JOINT_SPEED}], got {max_speed}")
        self.model = model
        self.index = SceneIndex.from_model(model)
        self.data = mujoco.MjData(model)
        self.lift = lift
        self.max_speed = max_speed
        self.climb_speed = climb_speed
        self.position_gain = position_gain
        self.orientation_gain = orientation_gain
        self._start: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def reset(self) -> None:
        """Forget the start poses (call at the start of every episode, or let the first call set them)."""
        self._start.clear()

    def _grip_pose(self, robot: int, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.data.qpos[self.index.arm_qpos[robot]] = q
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        site = self.index.grip_site[robot]
        return self.data.site_xpos[site].copy(), self.data.site_xmat[site].reshape(3, 3).copy()

    def arm_action(self, agent: str, q: np.ndarray) -> np.ndarray:
        """Velocities (rad/s) for ``agent``'s three actuated joints, given its 6 joint angles."""
        robot = AGENTS.index(agent)
        pos, rot = self._grip_pose(robot, np.asarray(q, dtype=float))
        if agent not in self._start:
            self._start[agent] = (pos, rot)
        pos0, rot0 = self._start[agent]
        climbed = pos[2] - pos0[2]
        up = self.climb_speed if climbed < self.lift else 0.0
        v = self.position_gain * (pos0 - pos)
        v[2] = up + (self.position_gain * (pos0[2] + self.lift - pos[2]) if up == 0.0 else 0.0)
        # rotation error: axis-angle of rot0 @ rot.T, world frame
        quat, quat0, neg, dq = np.empty(4), np.empty(4), np.empty(4), np.empty(4)
        mujoco.mju_mat2Quat(quat, rot.ravel())
        mujoco.mju_mat2Quat(quat0, rot0.ravel())
        mujoco.mju_negQuat(neg, quat)
        mujoco.mju_mulQuat(dq, quat0, neg)
        w = np.empty(3)
        mujoco.mju_quat2Vel(w, dq, 1.0)
        w *= self.orientation_gain
        mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.index.grip_site[robot])
        dofs = self.index.arm_dof[robot][list(ACTUATED_JOINTS)]
        jac = np.vstack([self._jacp[:, dofs], self._jacr[:, dofs]])
        qdot = np.linalg.lstsq(jac, np.concatenate([v, w]), rcond=None)[0]
        peak = np.abs(qdot).max()
        if peak > self.max_speed:
            qdot *= self.max_speed / peak
        return qdot.astype(np.float32)

    def __call__(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """PettingZoo-style: ``{agent: 6 joint angles}`` -> ``{agent: 3 joint velocities}``."""
        return {agent: self.arm_action(agent, observations[agent][:6]) for agent in AGENTS}



def scripted_warmup_policy(
    model: mujoco.MjModel,
    agent: str | None = None,
    start: Mapping[str, np.ndarray] | None = None,
    **lift_kwargs: float,
) -> Callable[[np.ndarray], np.ndarray]:
    """A warm-up behaviour policy (``model.warmup_policy``, see :mod:`sb3_aen.common.exploration`) that
    runs the scripted lift on a learner's own observations, so the replay buffer starts with lifts.

    :param model: the scene's compiled model (``env.unwrapped.model`` / ``parallel_env.model``).
    :param agent: ``"left"`` / ``"right"`` for one arm's learner, whose observation starts with its own 6
        joint angles (the team views); ``None`` for the centralized learner, whose observation starts with
        ``[left 6, right 6]`` and whose action is ``[left 3, right 3]``.
    :param start: ``{agent: 6 joint angles}`` of the episodes' start (the env's reset); the lift's reference
        pose. ``None``: taken on the first call, which must then be the first observation of an episode.
        The returned policy has ``reset()``, which the learners call before every episode's first action
        (:mod:`sb3_aen.common.exploration`): the reference is then re-taken from that episode's first
        observation, so perturbed starts (``init_noise``) get their own reference.
    :param lift_kwargs: :class:`ScriptedLift` options.
    """
    if agent is not None and agent not in AGENTS:
        raise ValueError(f"agent must be one of {AGENTS} or None (centralized), got {agent!r}")
    lift = ScriptedLift(model, **lift_kwargs)
    for name, q in (start or {}).items():
        lift.arm_action(name, np.asarray(q, dtype=float)[:6])  # the first call records the reference pose

    def act(observations: np.ndarray) -> np.ndarray:
        obs = np.atleast_2d(np.asarray(observations, dtype=float))
        if agent is not None:
            return np.stack([lift.arm_action(agent, row[:6]) for row in obs])
        # centralized: [left 6, right 6, ...] -> [left 3, right 3]
        return np.stack([np.concatenate([lift.arm_action(a, row[6 * k : 6 * k + 6]) for k, a in enumerate(AGENTS)])
                         for row in obs])

    act.lift = lift  # type: ignore[attr-defined]
    act.reset = lift.reset  # type: ignore[attr-defined]
    return act  # type: ignore[return-value]
