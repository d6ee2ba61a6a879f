"""sb3-aen: AEN-TD3 and AEN-SAC for Stable-Baselines3.

Importing the package registers the gymnasium ids (``sb3_aen/TwoArmLift-v0``). The learners are loaded
lazily so that ``sb3_aen.deploy`` (the robot-side controller) can be imported without torch or SB3.
"""

from __future__ import annotations

import importlib
from typing import Any

from sb3_aen.version import __version__

try:  # registration is cheap (entry points are strings); the env modules load on gymnasium.make
    import sb3_aen.envs  # noqa: F401
except ImportError:  # a deploy-only install without the simulator stack
    pass

_LAZY = {
    "AENTD3": "sb3_aen.aen_td3",
    "AENTD3Policy": "sb3_aen.aen_td3",
    "AENSAC": "sb3_aen.aen_sac",
    "AENSACPolicy": "sb3_aen.aen_sac",
    "ObservationLayout": "sb3_aen.aen_td3.layout",
    "Coordinator": "sb3_aen.multiagent",
    "TD3": "sb3_aen.td3",
}

__all__ = ["AENSAC", "AENTD3", "TD3", "AENSACPolicy", "AENTD3Policy", "Coordinator", "ObservationLayout", "__version__"]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'sb3_aen' has no attribute {name!r}")
