"""Two UR5e arms lift a pot together (the paper's section 3 task).

- :func:`parallel_env` -- PettingZoo ``ParallelEnv`` with agents ``"left"`` (robosuite's robot0) and
  ``"right"`` (robot1); each observes its 6 joint angles and commands 3 joint velocities.
- :class:`CentralizedTwoArmLift` -- gymnasium view (12-dim observation, 6-dim action), registered as
  ``sb3_aen/TwoArmLift-v0``.
- :class:`ScriptedLift` -- a scripted reference lift that solves the task within the action limits.
- :func:`write_video`, :func:`record_episode` -- GIF/MP4 of an episode (``render_mode="rgb_array"``).

Backends: ``backend="mujoco"`` (default; robosuite's scene stepped natively in MuJoCo) and
``backend="robosuite"`` (the reference). See ``docs/two_arm_lift.md``.
"""

import sb3_aen.envs  # noqa: F401  (MUJOCO_GL default before mujoco is imported; gymnasium id)
from sb3_aen.envs.two_arm_lift.centralized import CentralizedTwoArmLift
from sb3_aen.envs.two_arm_lift.env import TwoArmLiftParallelEnv, parallel_env
from sb3_aen.envs.two_arm_lift.render import record_episode, write_video
from sb3_aen.envs.two_arm_lift.scripted import ScriptedLift
from sb3_aen.envs.two_arm_lift.task import AGENTS, TwoArmLiftConfig

__all__ = [
    "AGENTS",
    "CentralizedTwoArmLift",
    "ScriptedLift",
    "TwoArmLiftConfig",
    "TwoArmLiftParallelEnv",
    "parallel_env",
    "record_episode",
    "write_video",
]
