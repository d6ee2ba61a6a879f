"""sb3-aen's hyperparameter presets: ``<algorithm>.yml`` files in rl-zoo3's format, keyed by env id.

They are package data (a wheel ships them), read through :mod:`importlib.resources`: ``sb3-aen train`` and
:func:`sb3_aen.workflows.config.load_hyperparams` take ``<algo>.yml`` from here, ``python -m sb3_aen.zoo train``
passes it to rl-zoo3 as ``--conf-file``. A source checkout also has them as ``zoo_hyperparams/`` (a link to this
folder), the path older command lines and run folders name.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def directory() -> Path:
    """The folder that holds the presets (a real folder: rl-zoo3 reads ``--conf-file`` by path)."""
    root = resources.files(__name__)
    if not isinstance(root, Path):  # e.g. imported from a zip archive
        raise RuntimeError(f"sb3-aen's presets are not in a folder ({root!r}); install sb3-aen as a regular package")
    return root


def path(name: str) -> Path:
    """The preset ``name`` (``"aen_td3.yml"``; ``"aen_td3"`` works too); ``FileNotFoundError`` names the known ones."""
    file = directory() / (name if name.endswith(".yml") else f"{name}.yml")
    if not file.is_file():
        raise FileNotFoundError(f"no preset {file.name} in {directory()} (there are {', '.join(names()) or 'none'})")
    return file


def names() -> list[str]:
    """The presets' file names, sorted (``["aen_sac.yml", "aen_td3.yml", ...]``)."""
    return sorted(entry.name for entry in resources.files(__name__).iterdir() if entry.name.endswith(".yml"))
