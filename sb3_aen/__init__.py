"""sb3-aen: AEN-TD3, AEN-SAC, AEN-TQC and AEN-CrossQ for Stable-Baselines3 (the last two on sb3-contrib).

Importing the package registers the gymnasium ids (``sb3_aen/TwoArmLift-v0``). The learners are loaded
lazily so that ``sb3_aen.deploy`` (the robot-side controller) can be imported without torch or SB3.
"""

from __future__ import annotations

import importlib
import importlib.util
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
    "AENTQC": "sb3_aen.aen_tqc",  # sb3-contrib (the contrib extra), imported only when named
    "AENTQCPolicy": "sb3_aen.aen_tqc",
    "AENCrossQ": "sb3_aen.aen_crossq",
    "AENCrossQPolicy": "sb3_aen.aen_crossq",
    "ObservationLayout": "sb3_aen.common.layout",
    "Coordinator": "sb3_aen.multiagent",
    "make_team": "sb3_aen.multiagent",
    "preset_team": "sb3_aen.workflows.recipe",  # a shipped preset's whole recipe (what sb3-aen train runs)
    "TD3": "sb3_aen.td3",
}

_CONTRIB = ("AENCrossQ", "AENCrossQPolicy", "AENTQC", "AENTQCPolicy")  # need the contrib extra (sb3-contrib)

__all__ = [
    "AENSAC",
    "AENTD3",
    "TD3",
    "AENSACPolicy",
    "AENTD3Policy",
    "Coordinator",
    "ObservationLayout",
    "__version__",
    "make_team",
    "preset_team",
]
# ``from sb3_aen import *`` imports every name in __all__: without sb3-contrib the contrib algorithms would make
# it fail, so they are listed only where they can be imported (named directly, they say which extra to install).
if importlib.util.find_spec("sb3_contrib") is not None:
    __all__ += _CONTRIB


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        try:
            module = importlib.import_module(_LAZY[name])
        except ModuleNotFoundError as exc:
            if (exc.name or "").split(".")[0] != "sb3_contrib":
                raise
            raise ImportError(f"sb3_aen.{name} needs sb3_contrib, which is not installed: pip install 'sb3-aen[contrib]'",
                              name="sb3_contrib") from None
        return getattr(module, name)
    raise AttributeError(f"module 'sb3_aen' has no attribute {name!r}")
