"""One process at a time per run folder: an advisory lock held while a run is trained, resumed or fine-tuned.

Two processes on one run write the same checkpoint and logs over each other (issue 28: a ``seeds --resume``
started while an earlier driver's workers still trained ran seed 2 twice and called it complete). The lock is
``fcntl.flock`` on ``RUN/.lock`` (a lock follows its file through the renames a run folder goes through; a
file beside the run would write outside the folder a command was pointed at). The kernel drops the lock when
its process dies, however it dies (SIGKILL included), so a stale lock never blocks a resume. The file records
the holder (pid, host) for the message a second process gets, and stays after the lock is released (removing
it would race a process about to lock it; ``share`` leaves it out). Re-entrant within a process (``seeds``
workers lock around ``resume_run``, which locks again). A run folder that does not exist yet is not locked:
a fresh ``train`` writes a private ``.partial-<pid>`` folder and commits it at the end. Where ``fcntl`` does not
exist (Windows) the lock is a no-op.
"""

from __future__ import annotations

import contextlib
import os
import socket
from collections.abc import Iterator
from pathlib import Path

from sb3_aen.workflows.runs import RunError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no advisory locks, runs are not guarded
    fcntl = None  # type: ignore[assignment]


class RunBusy(RunError):
    """The run folder is being trained by another live process."""


_held: dict[str, tuple[int, int]] = {}  # lock path -> (file descriptor, depth) held by this process


LOCK_NAME = ".lock"


def lock_path(run_dir: str | os.PathLike) -> Path:
    """The lock file of ``run_dir``."""
    return Path(run_dir).absolute() / LOCK_NAME


def holder(run_dir: str | os.PathLike) -> str | None:
    """Who holds ``run_dir``'s lock (``"pid 123 on host"``), or None when no live process does."""
    path = lock_path(run_dir)
    if fcntl is None or not path.is_file() or str(path) in _held:
        return None
    fd = os.open(path, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return _read_holder(path)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _read_holder(path: Path) -> str:
    try:
        return path.read_text().strip() or "another process"
    except OSError:
        return "another process"


@contextlib.contextmanager
def run_lock(run_dir: str | os.PathLike) -> Iterator[None]:
    """Hold ``run_dir``'s lock for the ``with`` block; :class:`RunBusy` if another live process holds it.

    A ``run_dir`` that is not a folder (not created yet) is not locked."""
    if fcntl is None or not Path(run_dir).is_dir():
        yield
        return
    path = lock_path(run_dir)
    key = str(path)
    if key in _held:
        fd, depth = _held[key]
        _held[key] = (fd, depth + 1)
        try:
            yield
        finally:
            fd, depth = _held[key]
            _held[key] = (fd, depth - 1)
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise RunBusy(f"{Path(run_dir)} is being trained by {_read_holder(path)}; wait for it to finish or stop it "
                      "(Ctrl-C leaves a resumable checkpoint), then resume") from None
    os.ftruncate(fd, 0)
    os.write(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode())
    _held[key] = (fd, 1)
    try:
        yield
    finally:
        fd, depth = _held[key]
        if depth > 1:  # pragma: no cover - nested blocks unwind inside out
            _held[key] = (fd, depth - 1)
        else:
            del _held[key]
            os.close(fd)  # releases the lock; the file stays (removing it would race a process about to lock it)


__all__ = ["LOCK_NAME", "RunBusy", "holder", "lock_path", "run_lock"]
