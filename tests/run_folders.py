"""Test fixtures made from the shipped checkpoints."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from sb3_aen.workflows.runs import RUN_MANIFEST


def copy_as_trained_run(shipped: Path, dst: Path) -> Path:
    """``shipped`` (a folder ``sb3-aen share`` wrote, e.g. ``checkpoints/td3``) copied to ``dst`` as the run folder
    ``sb3-aen train`` would have written: the same files without the share copy's marker (``shared_copy``), which
    is what the writing commands' ``--overwrite`` checks (a train folder is replaceable by train, a copy by share)."""
    shutil.copytree(shipped, dst)
    manifest = json.loads((dst / RUN_MANIFEST).read_text())
    manifest.pop("shared_copy", None)
    (dst / RUN_MANIFEST).write_text(json.dumps(manifest, indent=2))
    return dst
