"""Where ``sb3-aen deploy`` writes its logs: a fresh folder swapped in whole, never a mix with an older run's files.

A deploy writes run logs (CSV), command-profile plots and ``summary.json``. Written into an existing folder, the
files of an older run that this one does not write (an ``events.csv`` of a safe stop this run never had) stayed
and contradicted it. Now the output is built in a temporary folder next to the destination and swapped in at the
end (also when the run ended in a safe stop: its logs are what explain it). An existing destination is replaced
only if it is an earlier deploy output (it holds :data:`MARKER`): the default ``EXPORT/deploy_runs`` is the
latest deploy and is replaced like that, an explicit ``--out`` needs ``--overwrite``, and any other folder is
refused.

The temporary folder (``.<name>.tmp-<pid>-XXXX``) and the old one set aside during the swap (``.<name>.old-<pid>``)
carry the id of the deploy that made them. A deploy killed by SIGKILL leaves them behind; the next deploy to the
same destination removes those of deploys no longer running (:func:`remove_leftovers`), and ``export --overwrite``
does not carry them into the new export (:func:`is_leftover`).

The swap is written out here rather than taken from :mod:`sb3_aen.common.files` (which does the same for runs,
checkpoints and exports): the robot-side controller imports nothing from the rest of sb3_aen.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from pathlib import Path

MARKER = ".sb3-aen-deploy"
#: ``.<name>.tmp-<pid>-XXXX`` / ``.<name>.old-<pid>``; before issue 40 the temporary folder had no pid (``.tmp-XXXX``).
_LEFTOVER = re.compile(r"^\.(?P<name>.+)\.(?:tmp-(?P<tmp_pid>\d+)-[^/]+|old-(?P<old_pid>\d+)|tmp-(?P<legacy>[a-z0-9_]{8}))$")


def is_deploy_output(folder: Path) -> bool:
    return (folder / MARKER).is_file()


def _running(pid: int) -> bool:
    if pid == os.getpid():
        return True  # this process's own deploy (a caller in the same process): never another's leftover
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process: alive
    return True


def is_leftover(path: Path, name: str | None = None) -> bool:
    """``path`` is the temporary or set-aside folder of a deploy (to ``name``, if given) that is no longer running.

    A folder whose name carries no pid was made by an sb3-aen older than issue 40 (whose deploy is not expected to
    run beside this one's); it is taken for a deploy's only if it holds nothing but deploy logs.
    """
    m = _LEFTOVER.match(path.name)
    if m is None or not path.is_dir() or path.is_symlink() or (name is not None and m["name"] != name):
        return False
    pid = m["tmp_pid"] or m["old_pid"]
    if pid is None:  # no owner to ask: only a folder holding nothing but a deploy's logs is taken for one
        return _only_deploy_logs(path)
    return not _running(int(pid))


#: what a deploy writes into its folder (cli.run_deploy, cli._deploy_ur, RunLog.write_csv's ``.events.csv``)
_DEPLOY_LOG = re.compile(r"^(run\d+_(interp|hold)|ur_run)(\.events)?\.csv$|^command_profile(_start)?\.png$|"
                         r"^summary\.json$|^" + re.escape(MARKER) + "$")


def _only_deploy_logs(folder: Path) -> bool:
    # The same ``.<name>.tmp-XXXXXXXX`` pattern is sb3_aen.common.files.temp_folder's, used by train and export:
    # a folder with a checkpoint or a graph in it is another command's, perhaps still running.
    try:
        return all(entry.is_file() and _DEPLOY_LOG.match(entry.name) for entry in folder.iterdir())
    except OSError:
        return False


def remove_leftovers(folder: Path, name: str | None = None) -> list[Path]:
    """Remove from ``folder`` what killed deploys (to ``name``, if given) left there; returns what was removed."""
    removed: list[Path] = []
    try:
        entries = list(folder.iterdir())
    except OSError:
        return removed
    for entry in entries:
        if entry.name.startswith(".") and is_leftover(entry, name):
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    return removed


class DeployOutput:
    """A deploy's output folder, written in ``self.path`` (temporary) and committed to ``destination``.

    :param destination: the folder the logs end up in.
    :param overwrite: ``--overwrite`` was given.
    :param is_default: the destination is the default ``EXPORT/deploy_runs`` (replaced without ``--overwrite``).
    :raises ValueError: the destination exists and may not be replaced (the message says why).
    """

    def __init__(self, destination: Path, overwrite: bool, is_default: bool) -> None:
        self.destination = Path(destination)
        d = self.destination
        if d.exists() and not d.is_dir():
            raise ValueError(f"{d} exists and is not a folder; choose another --out")
        if d.is_dir() and any(d.iterdir()):
            if not is_deploy_output(d):
                raise ValueError(f"{d} is not an earlier deploy output; deploy replaces only its own logs. "
                                 "Choose another --out")
            if not (overwrite or is_default):
                raise ValueError(f"{d} holds an earlier deploy's logs; pass --overwrite to replace them")
        d.parent.mkdir(parents=True, exist_ok=True)
        remove_leftovers(d.parent, d.name)  # a killed deploy's temporary folders: nothing else removes them
        self.path = Path(tempfile.mkdtemp(prefix=f".{d.name}.tmp-{os.getpid()}-", dir=d.parent))
        self.path.chmod(0o755)

    def commit(self) -> Path:
        (self.path / MARKER).write_text(json.dumps({"written_by": "sb3-aen deploy"}) + "\n")
        d = self.destination
        if d.exists():
            old = d.with_name(f".{d.name}.old-{os.getpid()}")
            os.replace(d, old)
            os.replace(self.path, d)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(self.path, d)
        return d

    def discard(self) -> None:
        shutil.rmtree(self.path, ignore_errors=True)
