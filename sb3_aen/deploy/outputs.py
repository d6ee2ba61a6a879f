"""Where ``sb3-aen deploy`` writes its logs: a fresh folder swapped in whole, never a mix with an older run's files.

A deploy writes run logs (CSV), command-profile plots and ``summary.json``. Written into an existing folder, the
files of an older run that this one does not write (an ``events.csv`` of a safe stop this run never had) stayed
and contradicted it. Now the output is built in a temporary folder next to the destination and swapped in at the
end (also when the run ended in a safe stop: its logs are what explain it). An existing destination is replaced
only if it is an earlier deploy output (it holds :data:`MARKER`): the default ``EXPORT/deploy_runs`` is the
latest deploy and is replaced like that, an explicit ``--out`` needs ``--overwrite``, and any other folder is
refused.

The swap is written out here rather than taken from :mod:`sb3_aen.common.files` (which does the same for runs,
checkpoints and exports): the robot-side controller imports nothing from the rest of sb3_aen.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

MARKER = ".sb3-aen-deploy"


def is_deploy_output(folder: Path) -> bool:
    return (folder / MARKER).is_file()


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
        self.path = Path(tempfile.mkdtemp(prefix=f".{d.name}.tmp-", dir=d.parent))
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
