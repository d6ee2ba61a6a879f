"""Small file helpers: atomic writes (temp file then rename) and an append-only CSV log."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sb3_aen.common.files import atomic_write
from sb3_aen.workflows.config import ConfigError


def to_plain(obj: Any) -> Any:
    """JSON-safe copy of ``obj``: numpy scalars/arrays to Python, NaN/inf to ``None``, other objects to ``repr``."""
    if isinstance(obj, Mapping):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_plain(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, Path):
        return str(obj)
    return repr(obj)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to a temporary file next to ``path`` and rename it into place (:func:`.atomic_write`)."""
    return atomic_write(path, text)


def atomic_write_json(path: str | os.PathLike, data: Any) -> Path:
    """``atomic_write_text`` of ``data`` as indented JSON (through :func:`to_plain`)."""
    return atomic_write_text(path, json.dumps(to_plain(data), indent=2) + "\n")


def atomic_write_yaml(path: str | os.PathLike, data: Any) -> Path:
    return atomic_write_text(path, yaml.safe_dump(to_plain(data), sort_keys=False))


def read_json(path: str | os.PathLike) -> Any:
    """The JSON in ``path``; a damaged file raises ``ValueError`` naming it (not json's bare "Expecting value")."""
    with open(path) as f:
        try:
            return json.load(f)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not valid JSON ({exc})") from None


class CsvLog:
    """Append rows to a CSV file, one flushed line at a time (safe to read while training runs).

    :param path: the file; created with a header line, or appended to if it already has the same header.
        A file written before columns were added at the end (its header a prefix of ``fields``) gets the
        new header, its old rows empty in the new columns (rewritten atomically).
    :param fields: column names.
    """

    def __init__(self, path: str | os.PathLike, fields: Sequence[str]) -> None:
        self.path = Path(path)
        self.fields = list(fields)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fresh = not self.path.is_file() or self.path.stat().st_size == 0
        if not fresh:
            with open(self.path, newline="") as f:
                header = next(csv.reader(f), [])
            if header != self.fields and header == self.fields[: len(header)]:
                self._extend_header()
            elif header != self.fields:
                raise ValueError(f"{self.path}: existing header {header} differs from {self.fields}")
        self._file = open(self.path, "a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=self.fields, extrasaction="ignore")
        if fresh:
            self._writer.writeheader()
            self._file.flush()

    def _extend_header(self) -> None:
        with open(self.path, newline="") as f:
            rows = list(csv.reader(f))[1:]
        text = io.StringIO(newline="")
        writer = csv.writer(text)
        writer.writerow(self.fields)
        writer.writerows(row + [""] * (len(self.fields) - len(row)) for row in rows)
        atomic_write(self.path, text.getvalue())

    def write(self, row: Mapping[str, Any]) -> None:
        self._writer.writerow({k: _csv_value(row.get(k)) for k in self.fields})
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass


def _csv_value(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return int(bool(value))
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.6g}"
    return value


def read_csv(path: str | os.PathLike) -> list[dict[str, str]]:
    """Rows of a CSV file as dicts of strings (empty list if the file is missing)."""
    path = Path(path)
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def check_output_file(path: str | os.PathLike, overwrite: bool, suffixes: tuple[str, ...], what: str,
                      looks_right: Any = None) -> Path:
    """Refuse to write ``path`` over something: a folder, a file of another type, or (without ``overwrite``) any
    existing file; with ``overwrite``, only a file of this type that ``looks_right(path)`` accepts (an earlier
    output of the same command). Returns the path."""
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise ConfigError(f"{what} must end in {' or '.join(suffixes)}, got {str(path)!r}")
    if path.is_dir():
        raise ConfigError(f"{path} is a folder; give a file name ending in {' or '.join(suffixes)}")
    if path.exists():
        if not overwrite:
            raise ConfigError(f"{path} already exists; pass --overwrite to replace it")
        if not path.is_file() or (looks_right is not None and not looks_right(path)):
            raise ConfigError(f"{path} is not an earlier {what}; --overwrite only replaces one. Choose another name")
    probe_writable(path)
    return path


def probe_writable(path: str | os.PathLike) -> None:
    """Refuse (``ConfigError``) a destination whose folder cannot take a new file, before minutes of work (an
    evaluation, a rendering) would be lost on the final write. Probes the nearest existing folder with a temporary
    file, removed at once: permissions alone do not tell (root, read-only mounts)."""
    folder = Path(path).absolute().parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise ConfigError(f"cannot write {path}: {folder} does not take new files ({exc.strerror or exc})") from None


#: What makes a folder a source checkout: nothing a command writes belongs beside these.
CHECKOUT_MARKS = (".git", "pyproject.toml", "setup.py", "setup.cfg")
_PACKAGE_DIR = Path(__file__).resolve().parents[1]  # the sb3_aen package this runs from


def source_tree_mark(folder: str | os.PathLike) -> str | None:
    """Why ``folder`` is a source tree (``"pyproject.toml"``, ``"mypkg/__init__.py"``), or None: a checkout's mark,
    or a Python package in it (``__init__.py`` there or in a folder directly under it)."""
    folder = Path(folder)
    if not folder.is_dir():
        return None
    for name in (*CHECKOUT_MARKS, "__init__.py"):
        if (folder / name).exists():
            return name
    try:
        children = sorted(folder.iterdir())
    except OSError:
        return None
    return next((f"{c.name}/__init__.py" for c in children if c.is_dir() and (c / "__init__.py").is_file()), None)


def check_not_root_or_source(folder: str | os.PathLike, option: str, what: str) -> Path:
    """Refuse (``ConfigError``, one line) an output folder that is the filesystem root, lies inside the sb3_aen
    package, or is a source tree (:func:`source_tree_mark`): outputs go into a folder of their own, never among
    system or source files. Checked before anything is written; ``folder`` need not exist. Returns it."""
    folder = Path(folder)
    resolved = folder.resolve()
    if resolved == Path(resolved.anchor):
        raise ConfigError(f"{option} {folder} is the filesystem root; give a folder of their own for the {what}")
    if resolved != _PACKAGE_DIR and resolved.is_relative_to(_PACKAGE_DIR):
        raise ConfigError(f"{option} {folder} lies inside the sb3_aen package ({_PACKAGE_DIR}); give a folder of "
                          f"their own for the {what}")
    mark = source_tree_mark(resolved)
    if mark is not None:
        kind = "is or holds a Python package" if mark.endswith("__init__.py") else "is a source checkout"
        raise ConfigError(f"{option} {folder} {kind} ({mark}); give a folder of their own for the {what}")
    return folder


def is_evaluation_json(path: str | os.PathLike) -> bool:
    """An ``sb3-aen evaluate --json`` output (one evaluation, or ``{"evaluations": [...]}``), and not a run's own
    periodic-evaluation history (``RUN/evaluations.json``, the same shape: it is the run's record, never an output)."""
    path = Path(path)
    if path.name == "evaluations.json" and (path.parent / "run.json").is_file():
        return False
    try:
        data = read_json(path)
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and ("evaluations" in data or {"run", "success", "episodes"} <= set(data))


def is_video_file(path: str | os.PathLike) -> bool:
    """A GIF or MP4 file by its content (``GIF87a``/``GIF89a``, or an ``ftyp`` box), not only by its name."""
    try:
        with open(path, "rb") as f:
            head = f.read(12)
    except OSError:
        return False
    return head[:6] in (b"GIF87a", b"GIF89a") or head[4:8] == b"ftyp"
