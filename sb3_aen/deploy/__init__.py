"""Standalone controller for exported policies: numpy + onnxruntime only.

Nothing here imports torch, Stable-Baselines3, gymnasium or the simulator at import time (a test
checks it): the simulator backend imports the environment when it is built, the UR backend imports
``ur_rtde`` when it is built, and the plot imports matplotlib when it is drawn.

Typical use::

    from sb3_aen.deploy import build_controller, SimBackend
    loop, log = build_controller("exported/", SimBackend())
    report = loop.run()
"""

from sb3_aen.deploy.controller import build_controller
from sb3_aen.deploy.interpolator import Interpolator, tick_ratio
from sb3_aen.deploy.kinematics import Calibration, CalibrationError, PotEstimator, load_calibration, ur5e_fk
from sb3_aen.deploy.loop import ControlLoop, LoopConfig, LoopReport
from sb3_aen.deploy.manifest import (
    FORMAT,
    SCHEMA_VERSION,
    Field,
    Manifest,
    ManifestError,
    Normalization,
    PolicyEntry,
    load_manifest,
)
from sb3_aen.deploy.policy import CommandLayout, OnnxPolicy, TeamPolicy
from sb3_aen.deploy.robots import KinematicBackend, RobotBackend, RobotState, SimBackend, URBackend
from sb3_aen.deploy.runlog import RunLog, plot_runs
from sb3_aen.deploy.safety import SafetyFilter, SafetyLimits, SafetyResult

__all__ = [
    "FORMAT",
    "SCHEMA_VERSION",
    "Calibration",
    "CalibrationError",
    "CommandLayout",
    "ControlLoop",
    "Field",
    "Interpolator",
    "KinematicBackend",
    "LoopConfig",
    "LoopReport",
    "Manifest",
    "ManifestError",
    "Normalization",
    "OnnxPolicy",
    "PolicyEntry",
    "PotEstimator",
    "RobotBackend",
    "RobotState",
    "RunLog",
    "SafetyFilter",
    "SafetyLimits",
    "SafetyResult",
    "SimBackend",
    "TeamPolicy",
    "URBackend",
    "build_controller",
    "load_calibration",
    "load_manifest",
    "plot_runs",
    "tick_ratio",
    "ur5e_fk",
]
