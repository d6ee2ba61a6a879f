"""Moved to :mod:`sb3_aen.common.buffers` (shared by every AEN algorithm); this name is kept for imports and zips.

The module object is the same one, so ``sb3_aen.aen_td3.buffers.X is sb3_aen.common.buffers.X`` for every X.
"""

import sys
from typing import TYPE_CHECKING

from sb3_aen.common import buffers as _module

if TYPE_CHECKING:  # what a type checker sees here: the names of the module that replaces this one
    from sb3_aen.common.buffers import *  # noqa: F403

sys.modules[__name__] = _module
