"""A run's resumable checkpoint as one unit: written so that a crash at any point leaves either the previous
checkpoint or the new one, and checked (and repaired where that is safe) before a run is resumed.

A centralized run's checkpoint is two files in the run folder, ``model.zip`` and ``replay_buffer.pkl``; a crash
between writing one and the other used to leave a model 195 steps in with a buffer of 128 transitions, and the
resume went on silently without the 67 that were lost. Now both are written under temporary names, then a
*commit record* ``.checkpoint.pending.json`` (their names and SHA-256) is written atomically, then both are renamed
into place and the record becomes ``checkpoint.json``. On resume :func:`repair_checkpoint`:

- a commit record still pending: the save had finished writing; the renames it did not reach are completed
  (roll forward);
- temporary files without a record: the save never finished; they are deleted (the previous checkpoint stands);
- ``checkpoint.json`` present: the two files must be the ones it names, else the resume is refused.

A team's checkpoint (``team/``) is already written as a folder swapped into place (``Coordinator.save``); a crash
between its two renames leaves no ``team/`` but the previous one as ``.team.old-*`` and the new one as
``.team.tmp-*``: the new one is moved in when it is complete (its manifest is written last), else the old one;
leftovers are removed.

Logs are rows appended while training: after a crash they run ahead of the checkpoint, and the resumed run
would write those steps again. :func:`truncate_logs` drops the rows past the checkpoint's step count.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import re
import shutil
import warnings
from pathlib import Path
from typing import Any

from sb3_aen.common.files import atomic_write
from sb3_aen.workflows.io import atomic_write_json, read_json
from sb3_aen.workflows.runs import (
    BEST_DIR,
    EPISODES_CSV,
    EVALUATIONS_CSV,
    MODEL_ZIP,
    RUN_MANIFEST,
    SNAPSHOTS_DIR,
    STAGES_DIR,
    TEAM_DIR,
    RunError,
)

REPLAY_BUFFER = "replay_buffer.pkl"
CHECKPOINT_JSON = "checkpoint.json"
PENDING_JSON = ".checkpoint.pending.json"
TEAM_MANIFEST = "manifest.json"


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def save_single_checkpoint(model: Any, run_dir: Path, replay_buffer: bool) -> Path:
    """``model.zip`` (and ``replay_buffer.pkl``) of a centralized run, committed as one unit."""
    pid = os.getpid()
    staged = {MODEL_ZIP: run_dir / f".{MODEL_ZIP}.tmp-{pid}.zip"}
    model.save(staged[MODEL_ZIP])
    if replay_buffer:
        staged[REPLAY_BUFFER] = run_dir / f".{REPLAY_BUFFER}.tmp-{pid}.pkl"
        model.save_replay_buffer(staged[REPLAY_BUFFER])
    else:  # a model without its buffer is no resumable checkpoint: an older buffer must not pair with it
        (run_dir / CHECKPOINT_JSON).unlink(missing_ok=True)
    record = {
        "num_timesteps": int(model.num_timesteps),
        "files": {name: {"staged": tmp.name, "sha256": _sha256(tmp)} for name, tmp in staged.items()},
    }
    atomic_write_json(run_dir / PENDING_JSON, record)  # the commit point
    _complete(run_dir, record)
    return run_dir / MODEL_ZIP


def _complete(run_dir: Path, record: dict[str, Any]) -> None:
    for name, entry in record["files"].items():
        tmp = run_dir / entry["staged"]
        if tmp.is_file():
            os.replace(tmp, run_dir / name)
    if REPLAY_BUFFER in record["files"]:
        os.replace(run_dir / PENDING_JSON, run_dir / CHECKPOINT_JSON)
    else:
        (run_dir / PENDING_JSON).unlink()


_SWAP_NAME = re.compile(r"^\.(.+)\.(?:tmp|old)-[^.]*$")


def repair_checkpoint(run_dir: Path, kind: str) -> list[str]:
    """Bring ``run_dir``'s checkpoint to a consistent state before a resume; returns what was done (or
    raises :class:`RunError` when the files on disk do not belong together). ``best/`` and the snapshots are
    swapped in as whole folders too: a save of one cut short is completed or discarded the same way."""
    notes = _repair_swapped(run_dir, TEAM_DIR, TEAM_MANIFEST) if kind == "team" else _repair_single(run_dir)
    notes += _repair_swapped(run_dir, BEST_DIR, RUN_MANIFEST)
    for sub in (SNAPSHOTS_DIR, STAGES_DIR):  # folders of run folders (snapshots, a fine-tune's stages)
        parent = run_dir / sub
        if parent.is_dir():
            # ".<name>.tmp-XXXX" / ".<name>.old-XXXX"; a stage's name has dots of its own (delta_0.015)
            names = {m.group(1) for p in parent.iterdir() if (m := _SWAP_NAME.match(p.name))}
            for name in sorted(names):
                notes += [f"{sub}/: {n}" for n in _repair_swapped(parent, name, RUN_MANIFEST)]
    return notes


def _repair_single(run_dir: Path) -> list[str]:
    notes: list[str] = []
    pending = run_dir / PENDING_JSON
    if pending.is_file():
        record = read_json(pending)
        for entry in record["files"].values():
            tmp = run_dir / entry["staged"]
            if tmp.is_file() and _sha256(tmp) != entry["sha256"]:
                raise RunError(f"{tmp}: does not match the interrupted save's record; cannot resume safely")
        _complete(run_dir, record)
        notes.append(f"completed a checkpoint save cut short at {record['num_timesteps']} steps")
    strays = [*sorted(run_dir.glob(f".{MODEL_ZIP}.tmp-*")), *sorted(run_dir.glob(f".{REPLAY_BUFFER}.tmp-*")),
              # atomic_write_json's own temporary files of the two records, left by a kill inside that write
              *sorted(run_dir.glob(f".{PENDING_JSON}.*.tmp.json")), *sorted(run_dir.glob(f".{CHECKPOINT_JSON}.*.tmp.json"))]
    for stray in strays:
        stray.unlink()
        notes.append(f"removed {stray.name} (a save that never finished; the previous checkpoint stands)")
    record_file = run_dir / CHECKPOINT_JSON
    if record_file.is_file():
        record = read_json(record_file)
        for name, entry in record["files"].items():
            path = run_dir / name
            if not path.is_file() or _sha256(path) != entry["sha256"]:
                raise RunError(
                    f"{run_dir}: {name} is not the file of the checkpoint at {record['num_timesteps']} steps "
                    f"({CHECKPOINT_JSON}); model and replay buffer are from different saves, so resuming would lose "
                    "transitions. Retrain, or fine-tune the model (it needs no buffer)"
                )
    return notes


def _repair_swapped(parent: Path, name: str, marker: str) -> list[str]:
    """A folder ``parent/name`` written by :func:`~sb3_aen.common.files.replace_folder` (``team/``, ``best/``, a
    snapshot): if a save was cut between its two renames, move the new copy in when it is complete (``marker``,
    written last, is there), else the old one; remove the leftovers of saves cut short."""
    notes: list[str] = []
    folder = parent / name
    tmps = sorted(parent.glob(f".{name}.tmp-*"), key=lambda p: p.stat().st_mtime)
    olds = sorted(parent.glob(f".{name}.old-*"), key=lambda p: p.stat().st_mtime)
    if not folder.exists():
        complete = [t for t in tmps if (t / marker).is_file()]
        source = complete[-1] if complete else (olds[-1] if olds else None)
        if source is None:
            return notes
        os.rename(source, folder)
        notes.append(f"restored {name}/ from {source.name} (a save cut short between its two renames)")
    for leftover in [*tmps, *olds]:
        if leftover.exists():
            shutil.rmtree(leftover, ignore_errors=True)
            notes.append(f"removed {leftover.name} (left by an interrupted save)")
    return notes


def truncate_logs(run_dir: Path, num_timesteps: int) -> list[str]:
    """Drop the rows of ``episodes.csv`` / ``evaluations.csv`` written after the checkpoint's step count (a crash
    left them; the resumed run writes those steps again). Rewritten atomically."""
    notes: list[str] = []
    for name in (EPISODES_CSV, EVALUATIONS_CSV):
        path = run_dir / name
        if not path.is_file():
            continue
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
        if not rows or "timesteps" not in rows[0]:
            continue
        col = rows[0].index("timesteps")
        keep = [rows[0]] + [r for r in rows[1:] if len(r) > col and r[col] and float(r[col]) <= num_timesteps]
        if len(keep) == len(rows):
            continue
        text = io.StringIO(newline="")
        csv.writer(text).writerows(keep)
        atomic_write(path, text.getvalue())
        notes.append(f"dropped {len(rows) - len(keep)} row(s) of {name} past the checkpoint's {num_timesteps} steps")
    evaluations_json = run_dir / "evaluations.json"
    if evaluations_json.is_file():
        data = read_json(evaluations_json)
        evaluations = data.get("evaluations") if isinstance(data, dict) else None
        if isinstance(evaluations, list):
            kept = [r for r in evaluations if int(r.get("timesteps", 0)) <= num_timesteps]
            if len(kept) != len(evaluations):
                atomic_write_json(evaluations_json, {**data, "evaluations": kept})
    return notes


def prepare_resume(run_dir: Path, kind: str) -> list[str]:
    """Repair the checkpoint and trim the logs of ``run_dir`` before a resume; each repair is also warned
    (``RuntimeWarning``), so a resumed run says what a crash had left."""
    notes = repair_checkpoint(run_dir, kind)
    steps = checkpoint_steps(run_dir, kind)
    if steps is not None:
        notes += truncate_logs(run_dir, steps)
    for note in notes:
        warnings.warn(f"{run_dir}: {note}", RuntimeWarning, stacklevel=3)
    return notes


def checkpoint_steps(run_dir: Path, kind: str) -> int | None:
    """Steps of the checkpoint on disk (team manifest or the single model's commit record), if recorded."""
    if kind == "team":
        try:
            return int(json.loads((run_dir / TEAM_DIR / TEAM_MANIFEST).read_text())["num_timesteps"])
        except (OSError, ValueError, KeyError):
            return None
    record = run_dir / CHECKPOINT_JSON
    return int(read_json(record)["num_timesteps"]) if record.is_file() else None
