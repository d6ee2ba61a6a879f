"""Moved to :mod:`sb3_aen.common.exploration` (shared by every AEN algorithm); this name is kept for imports and zips.

The module object is the same one, so ``sb3_aen.aen_td3.exploration.X is sb3_aen.common.exploration.X`` for every X.
"""

import sys
from typing import TYPE_CHECKING

from sb3_aen.common import exploration as _module

if TYPE_CHECKING:  # what a type checker sees here: the names of the module that replaces this one
    from sb3_aen.common.exploration import *  # noqa: F403

sys.modules[__name__] = _module
