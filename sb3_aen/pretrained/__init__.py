"""The shipped teams, inside the package: ``pretrained:aen_td3`` and ``pretrained:td3`` wherever a run folder goes.

Policy-only copies (``sb3-aen share --policy-only``: weights, config and run manifest; no optimizer state, replay
buffer or logs; about 1.5 MB each) of the checkout's ``checkpoints/aen_td3`` and ``checkpoints/td3`` (their
README says how each was trained and judged), so that a pip install has them too:

    sb3-aen evaluate pretrained:aen_td3 --physics reference --starts 20
    sb3-aen export pretrained:aen_td3 --out exported/aen_td3
    Coordinator.load("pretrained:aen_td3", env=parallel_env(...))

They are read-only: ``evaluate`` prints its table without writing a record into the installed package (``--json
FILE`` writes one where you say), and commands that write take an ``--out`` of their own.
"""

from __future__ import annotations

import argparse
import os
from importlib import resources
from pathlib import Path
from typing import TypeGuard

PREFIX = "pretrained:"


def directory() -> Path:
    """The folder that holds the shipped run folders."""
    root = resources.files(__name__)
    if not isinstance(root, Path):  # e.g. imported from a zip archive
        raise RuntimeError(f"sb3-aen's pretrained teams are not in a folder ({root!r}); install sb3-aen as a regular package")
    return root


def names() -> list[str]:
    """The shipped run folders' names, sorted (``["aen_td3", "td3"]``)."""
    return sorted(entry.name for entry in directory().iterdir() if (entry / "run.json").is_file())


def is_pretrained_name(source: object) -> TypeGuard[str]:
    return isinstance(source, str) and source.startswith(PREFIX)


def path(name: str) -> Path:
    """The run folder of ``name`` (``"aen_td3"``; ``"pretrained:aen_td3"`` works too); FileNotFoundError names the known."""
    name = name[len(PREFIX):] if name.startswith(PREFIX) else name
    folder = directory() / name
    if not name or "/" in name or os.sep in name or not (folder / "run.json").is_file():
        raise FileNotFoundError(f"no pretrained team {name!r} (there are: {', '.join(PREFIX + n for n in names())})")
    return folder


def resolve(source: str | os.PathLike) -> str | os.PathLike:
    """``pretrained:NAME`` -> its run folder; any other path unchanged."""
    return path(source) if is_pretrained_name(source) else source


def is_pretrained(folder: str | os.PathLike) -> bool:
    """Whether ``folder`` lies inside the installed package's pretrained teams (which nothing may write into)."""
    try:
        return Path(folder).resolve().is_relative_to(directory().resolve())
    except (OSError, RuntimeError):
        return False


def run_argument(text: str) -> str:
    """An ``argparse`` type for a command's run folder: ``pretrained:NAME`` becomes its folder, a path stays a path."""
    try:
        return os.fspath(resolve(text))
    except FileNotFoundError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
