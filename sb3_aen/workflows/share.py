"""Copy a run folder for sharing (``sb3-aen share``): what a colleague or a repository needs, nothing else.

A run folder written by ``sb3-aen train`` holds the replay buffers of a resumable checkpoint (tens of MB each)
and the absolute paths of the machine that trained it (the hyperparameter file, the ``--out`` of the command
line, SB3's recorded ``tensorboard_log`` inside each zip). The shared copy keeps the models, the config and the
training logs (``episodes.csv``, ``evaluations.*``, ``tb/``), drops the buffers, and rewrites those paths:

- a path inside this checkout becomes relative to it (``sb3_aen/presets/aen_td3.yml``);
- any other absolute path in the recorded command line becomes ``runs/<its last folder>``;
- the zips' ``tensorboard_log`` is cleared (a loaded model logs where its new owner says).

The copy is still a run folder: ``sb3-aen evaluate``, ``export``, ``finetune`` and the demo read it; it cannot be
resumed with its old buffer (``finetune`` refills one).

``policy_only=True`` (``--policy-only``) keeps only what acting and judging need: the final checkpoint's weights
with each optimizer's state emptied (Adam's moment estimates are as large as the weights; a fine-tune of the copy
starts its optimizers afresh), no ``best/``, snapshots, stages or TensorBoard logs. The shipped teams of
``sb3_aen.pretrained`` are such copies (about a third of a full zip's size).
"""

from __future__ import annotations

import io
import json
import os
import shutil
import zipfile
import zlib
from pathlib import Path
from typing import Any

import torch as th

from sb3_aen.common.files import replace_folder, temp_folder
from sb3_aen.multiagent.team_checkpoint import MANIFEST as TEAM_MANIFEST
from sb3_aen.multiagent.team_checkpoint import MANIFEST_FORMAT as TEAM_FORMAT
from sb3_aen.multiagent.team_checkpoint import read_manifest as read_team_manifest
from sb3_aen.multiagent.team_checkpoint import sha256_of, verify_team_files
from sb3_aen.workflows.config import hyperparams_dir
from sb3_aen.workflows.io import read_json
from sb3_aen.workflows.locks import LOCK_NAME
from sb3_aen.workflows.runs import RUN_MANIFEST, RunError, check_replaceable, read_run, write_manifest

BUFFER_SUFFIX = "replay_buffer.pkl"
OPTIMIZER_SUFFIX = "optimizer.pth"  # SB3's zip members "actor.optimizer.pth", "critic.optimizer.pth", "aen.optimizer.pth"
# what a policy-only copy leaves out (folders of the run, by their first path part)
NOT_POLICY = ("best", "snapshots", "stages", "tb")


def _portable(value: Any, checkout: Path) -> Any:
    """One recorded string, with machine paths made portable (see the module docstring)."""
    if not isinstance(value, str) or not os.path.isabs(value):
        return value
    path = Path(value)
    try:
        return path.resolve().relative_to(checkout).as_posix()
    except ValueError:
        return f"runs/{path.name}" if path.name else "runs"


def _portable_config(config: dict[str, Any], checkout: Path) -> dict[str, Any]:
    out = dict(config)
    for key, value in config.items():
        if isinstance(value, str):
            out[key] = _portable(value, checkout)
        elif isinstance(value, list):
            out[key] = [_portable(v, checkout) for v in value]
    return out


def _verify_teams(src: Path) -> None:
    """Every team checkpoint of the run (``team/``, ``best/team/``, snapshots', stages') holds the zips its manifest
    recorded, checked before anything is copied: a zip with one flipped byte used to surface as a BadZipFile
    traceback from the copy, where evaluate, export and finetune name the SHA-256 mismatch."""
    for team_manifest in sorted(src.rglob(TEAM_MANIFEST)):
        try:
            manifest = read_team_manifest(team_manifest.parent)
        except (ValueError, FileNotFoundError):
            continue  # not a team checkpoint's manifest (the copy keeps it as a file)
        try:
            verify_team_files(team_manifest.parent, manifest)
        except ValueError as exc:
            raise RunError(f"{src}: {exc}") from None


def _clear_tensorboard_log(src: Path, dst: Path, policy_only: bool = False) -> None:
    """Copy an SB3 zip with ``data['tensorboard_log']`` set to null (every other member byte-identical, but the
    optimizers' states emptied with ``policy_only``)."""
    try:
        _rewrite_zip(src, dst, policy_only)
    except (zipfile.BadZipFile, zlib.error, EOFError, json.JSONDecodeError) as exc:  # damaged; no digest to name it
        raise RunError(f"{src}: not a readable model zip ({exc}); it was damaged after it was saved") from None


def _rewrite_zip(src: Path, dst: Path, policy_only: bool = False) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            payload = zin.read(item.filename)
            if item.filename == "data":
                data = json.loads(payload)
                if "tensorboard_log" in data:
                    data["tensorboard_log"] = None
                payload = json.dumps(data, indent=4).encode()
            elif policy_only and item.filename.endswith(OPTIMIZER_SUFFIX):
                payload = _empty_optimizer_state(payload)
            zout.writestr(item, payload)


def _empty_optimizer_state(payload: bytes) -> bytes:
    """An optimizer's ``state_dict`` with its per-parameter state dropped (the param groups, learning rate included,
    kept): SB3's ``load`` still finds every optimizer it expects, and loads it as a fresh one."""
    state = th.load(io.BytesIO(payload), map_location="cpu", weights_only=True)
    out = io.BytesIO()
    th.save({**state, "state": {}}, out)
    return out.getvalue()


def _restamp_team_digests(src: Path, copy: Path) -> None:
    """The copy's zips differ from the source's (``tensorboard_log`` cleared), so each team manifest of the copy
    (``team/``, ``best/team/``, the snapshots' and stages') records their new SHA-256, after checking the source's
    zips are the ones its manifest recorded: share never stamps a swapped or edited zip as the team's own."""
    for team_manifest in sorted(copy.rglob(TEAM_MANIFEST)):
        manifest = json.loads(team_manifest.read_text())
        if manifest.get("format") != TEAM_FORMAT:
            continue
        source_team = src / team_manifest.parent.relative_to(copy)
        try:
            verify_team_files(source_team, read_team_manifest(source_team))
        except ValueError as exc:
            raise RunError(f"{src}: {exc}") from None
        for entry in (manifest.get("files") or {}).values():
            if isinstance(entry, dict) and entry.get("sha256"):
                entry["sha256"] = sha256_of(team_manifest.parent / entry["model"])
        team_manifest.write_text(json.dumps(manifest, indent=2) + "\n")


def _copy_one(path: Path, target: Path, checkout: Path, policy_only: bool = False) -> None:
    """One file or folder of the run into the shared copy (buffers skipped, paths made portable)."""
    if path.is_dir():
        target.mkdir(parents=True, exist_ok=True)
    elif path.name.endswith(BUFFER_SUFFIX) or path.name == LOCK_NAME:
        return  # buffers are large and machine-bound; the lock file is the training process's, not data
    elif path.name.startswith("evaluation") and path.suffix == ".json" and path.name != "evaluations.json":
        return  # `sb3-aen evaluate` output: names the machine's run path, and the copy can re-evaluate itself
    elif path.suffix == ".zip":
        _clear_tensorboard_log(path, target, policy_only)
    elif path.name == "config.json":
        target.write_text(json.dumps(_portable_config(json.loads(path.read_text()), checkout), indent=2) + "\n")
    elif path.name == "manifest.json":
        manifest = json.loads(path.read_text())
        for entry in (manifest.get("files") or {}).values():
            if isinstance(entry, dict):
                entry.pop("replay_buffer", None)
        target.write_text(json.dumps(manifest, indent=2) + "\n")
    else:
        shutil.copy2(path, target)


def share_run(run_dir: str | os.PathLike, out_dir: str | os.PathLike, *, overwrite: bool = False,
              policy_only: bool = False) -> Path:
    """Write a shareable copy of ``run_dir`` to ``out_dir`` and return it.

    :param run_dir: a run folder written by ``sb3-aen train`` / ``finetune`` (complete or interrupted).
    :param out_dir: the copy (refused if it exists and is not empty, unless ``overwrite``).
    :param overwrite: replace an existing ``out_dir`` (only once the new copy is complete).
    :param policy_only: the final checkpoint's weights and the run's small files only (see the module docstring).
    :raises RunError: ``run_dir`` is not a run folder, or has no model.
    """
    src = Path(run_dir)
    read_run(src)  # checks the folder and its checkpoint
    dst = Path(out_dir)
    if dst.resolve() == src.resolve():
        raise RunError(f"{dst} is the run folder itself; share it into another folder")
    if dst.resolve().is_relative_to(src.resolve()):
        raise RunError(f"{dst} lies inside the run folder {src}; share it into another folder")
    if dst.exists() and not dst.is_dir():
        raise RunError(f"{dst} exists and is not a folder")
    if dst.exists() and any(dst.iterdir()):
        if not overwrite:
            raise FileExistsError(f"{dst} already exists and is not empty (pass overwrite=True / --overwrite)")
        # only an earlier copy by share, and never a folder that holds the source (e.g. --out runs)
        check_replaceable(dst, "share", protect=[src])
    _verify_teams(src)
    checkout = hyperparams_dir().parents[1].resolve()  # the presets are <checkout>/sb3_aen/presets/
    tmp = temp_folder(dst)
    try:
        for path in sorted(src.rglob("*")):
            relative = path.relative_to(src)
            if policy_only and relative.parts[0] in NOT_POLICY:
                continue
            _copy_one(path, tmp / relative, checkout, policy_only)
        _restamp_team_digests(src, tmp)
        manifest = read_json(tmp / RUN_MANIFEST)
        manifest["shared_copy"] = True  # the marker share --overwrite checks before replacing a folder
        if policy_only:
            manifest["policy_only"] = True
        write_manifest(tmp, manifest)
        replace_folder(tmp, dst)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    read_run(dst)  # the copy is a loadable run folder
    return dst
