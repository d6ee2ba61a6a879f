"""Module names of sb3-aen 0.1 that files on disk still name: importable for loading those files, for nothing else.

``sb3_aen/aen_td3/buffers.py``, ``exploration.py`` and ``layout.py`` moved to :mod:`sb3_aen.common` when AEN-SAC,
AEN-TQC and AEN-CrossQ came to share them. An SB3 zip pickles classes by their module path, and AEN-TD3 zips written
by sb3-aen 0.1 (before the move) name their ``replay_buffer_class`` ``sb3_aen.aen_td3.buffers.AENReplayBuffer``, e.g.
``tests/data/aen_td3_pre_mixin_team/{left,right}.zip`` (the AEN-TD3 team shipped with 0.1; its manifest says
``"sb3_aen": "0.1.0"``). Unpickling that name imports ``sb3_aen.aen_td3.buffers``; were it gone, SB3 would warn and
drop the class, and the loaded model's replay buffer would no longer be the AEN's. ``sb3_aen.aen_td3.exploration``
and ``sb3_aen.aen_td3.layout`` are kept for the same reason: an object of those modules pickled by 0.1 (an
``ObservationLayout`` in a model's kwargs, say) names them.

Each old name is the current module itself (an alias in ``sys.modules``, made when :mod:`sb3_aen.aen_td3` is
imported, which importing an old name does first), so an object loaded by an old name is an instance of the current
class. Nothing in sb3-aen, its tests, benchmarks or examples imports the old names (``tests/test_architecture.py``
checks it): import :mod:`sb3_aen.common.buffers`, :mod:`sb3_aen.common.exploration`, :mod:`sb3_aen.common.layout`.
This is the one place such names are kept: a module renamed later whose old name a saved file holds goes here.
"""

from __future__ import annotations

import importlib
import sys

# old module name -> the module that holds its contents now
LEGACY_MODULES: dict[str, str] = {
    "sb3_aen.aen_td3.buffers": "sb3_aen.common.buffers",
    "sb3_aen.aen_td3.exploration": "sb3_aen.common.exploration",
    "sb3_aen.aen_td3.layout": "sb3_aen.common.layout",
}

for _old, _new in LEGACY_MODULES.items():
    sys.modules.setdefault(_old, importlib.import_module(_new))
