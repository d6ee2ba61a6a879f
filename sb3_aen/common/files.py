"""How sb3-aen writes files and folders: atomically, and with the permissions of an ordinary file.

- :func:`atomic_write` (bytes or text) and :func:`atomic_path` (for writers that take a file name: ``np.savez``,
  ``fig.savefig``, ``imageio``, ``zipfile``, ``model.save``): a temporary file in the same folder, flushed to disk,
  then renamed over the destination, so a reader or a crash sees the old file or the new one, never half of one.
- :func:`temp_folder` and :func:`replace_folder`: a folder (a run, a team checkpoint, an export, a shared copy)
  built next to its destination and swapped in whole.

``tempfile.mkstemp`` / ``mkdtemp`` create 0600 files and 0700 folders; renamed into place they would keep those,
so run files, team checkpoints and exports came out unreadable to colleagues under the usual umask 0022. Everything
written here gets 0666 / 0777 less the umask, as ``open`` / ``mkdir`` would give.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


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


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary file name next to ``path`` to write to; renamed over ``path`` when the block ends without error.

    The temporary name keeps ``path``'s suffix (``.plot.png.k3j9.tmp.png``), so writers that choose the format by
    the suffix (matplotlib, imageio, ``np.savez``) write the right one. On success the file is flushed to disk,
    given the permissions of a normally created file and renamed into place (``os.replace``); on an error it is
    removed and ``path`` is left as it was::

        with atomic_path(out / "model.zip") as tmp:
            model.save(tmp)

    :param path: the destination (its folder is created if needed).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        _fsync_file(tmp)
        as_created(tmp, folder=False)  # mkstemp's 0600 would travel with the rename
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_table_and_record(out: str | os.PathLike, table: str, record: Any) -> Path:
    """A benchmark's output: the markdown ``table`` at ``out`` and ``record`` as JSON beside it (``.json``), each
    written atomically. Returns ``out``."""
    out = Path(out)
    atomic_write(out, table)
    atomic_write(out.with_suffix(".json"), json.dumps(record, indent=1))
    return out


def atomic_write(path: str | os.PathLike, data: bytes | str, encoding: str = "utf-8") -> Path:
    """Write ``data`` (bytes, or text encoded with ``encoding``, newlines as given) to ``path`` atomically.

    :param path: the destination (replaced if it exists; its folder is created if needed).
    :param data: the whole content.
    :param encoding: the encoding of text.
    :return: ``path``.
    """
    payload = data.encode(encoding) if isinstance(data, str) else bytes(data)
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(payload)
    return path


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def temp_folder(final: str | os.PathLike) -> Path:
    """A new empty folder ``.<name>.tmp-XXXX`` next to ``final``, with the permissions of a normally created folder
    (not mkdtemp's 0700): where a folder is built before :func:`replace_folder` swaps it in."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    return as_created(tempfile.mkdtemp(prefix=f".{final.name}.tmp-", dir=final.parent), folder=True)


def replace_folder(tmp: str | os.PathLike, final: str | os.PathLike) -> Path:
    """Swap the complete folder ``tmp`` in as ``final``: rename ``final`` aside (``.<name>.old-XXXX``), rename ``tmp``
    into place, remove the old one. Without an existing ``final``, ``tmp`` is just renamed.

    Each step is one rename, so ``final`` is at every moment the old folder, the new one, or (between the two
    renames) absent with both complete beside it: a crash there leaves ``.<name>.old-*`` and ``tmp`` whole (a
    team checkpoint is restored from them on resume, :func:`sb3_aen.workflows.run_checkpoints.repair_checkpoint`).
    An error raised by the second rename puts the old folder back.

    :param tmp: the new folder, complete, in the same file system as ``final`` (e.g. from :func:`temp_folder`).
    :param final: the destination.
    :return: ``final``.
    """
    tmp, final = Path(tmp), Path(final)
    if not (final.exists() or final.is_symlink()):
        os.replace(tmp, final)
        return final
    old = final.with_name(f".{final.name}.old-{uuid.uuid4().hex[:8]}")
    os.replace(final, old)
    try:
        os.replace(tmp, final)
    except BaseException:
        os.replace(old, final)
        raise
    if old.is_dir() and not old.is_symlink():
        shutil.rmtree(old, ignore_errors=True)
    else:
        old.unlink(missing_ok=True)
    return final
