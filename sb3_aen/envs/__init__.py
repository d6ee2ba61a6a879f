"""Environments: the two-arm lift task (robosuite reference + native MuJoCo backend).

Importing this package registers the gymnasium id ``sb3_aen/TwoArmLift-v0`` (the centralized
single-learner view). It imports no learner (no torch, no stable_baselines3) and does not import
robosuite until a robosuite-backed env (or the native backend's scene) is built.
"""

import os
import sys

# Offscreen rendering on CPU: MuJoCo picks its OpenGL backend when `mujoco` is first imported.
if sys.platform.startswith("linux"):
    os.environ.setdefault("MUJOCO_GL", "osmesa")

import gymnasium as gym

TWO_ARM_LIFT_ID = "sb3_aen/TwoArmLift-v0"

if TWO_ARM_LIFT_ID not in gym.registry:
    gym.register(
        id=TWO_ARM_LIFT_ID,
        entry_point="sb3_aen.envs.two_arm_lift.centralized:CentralizedTwoArmLift",
        # the task counts its own horizon (configurable); no TimeLimit wrapper on top
        max_episode_steps=None,
    )

__all__ = ["TWO_ARM_LIFT_ID"]
