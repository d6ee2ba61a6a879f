"""File permissions of what sb3-aen writes atomically.

``tempfile.mkstemp`` / ``mkdtemp`` create 0600 files and 0700 folders; renamed into place they would keep those,
so run files, team checkpoints and exports came out unreadable to colleagues under the usual umask 0022.
"""

from __future__ import annotations

import os
from pathlib import Path


def umask() -> int:
    """The process's umask (read without changing it for longer than the call)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def as_created(path: str | os.PathLike, folder: bool | None = None) -> Path:
    """Give ``path`` the mode an ordinary ``open`` / ``mkdir`` would have (0666 / 0777 less the umask)."""
    path = Path(path)
    is_folder = path.is_dir() if folder is None else folder
    path.chmod((0o777 if is_folder else 0o666) & ~umask())
    return path
