"""The run folder: what ``sb3-aen train`` / ``finetune`` write, and the checks made before one is read.

A run folder::

    RUN/
      run.json          manifest: format, version, algo, env, backend, seed, timesteps, status, model location
      config.json       the exact resolved config (raw hyperparameters after overrides, env kwargs, command)
      config.yml        the same hyperparameters in rl-zoo3's format ({env_id: {...}}), usable as --hyperparams
      model.zip         td3: the SB3 zip            | team/  aen_td3, itd3: Coordinator.save folder
      episodes.csv      one row per training episode (return, length, pot height final/max, tilt, safety, success)
      evaluations.csv   periodic noise-free evaluations (and evaluations.json, with first_success_timesteps)
      tb/               TensorBoard logs (one run per agent for a team)
      evaluation.json   written by ``sb3-aen evaluate``
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_aen.common.files import replace_folder
from sb3_aen.version import __version__
from sb3_aen.workflows.config import ALGOS, ENVS, ConfigError
from sb3_aen.workflows.io import atomic_write_json, read_json

RUN_MANIFEST = "run.json"
RUN_FORMAT = "sb3_aen.run"
RUN_FORMAT_VERSION = 1
CONFIG_JSON = "config.json"
CONFIG_YAML = "config.yml"
MODEL_ZIP = "model.zip"
TEAM_DIR = "team"
BEST_DIR = "best"  # the checkpoint of the best noise-free evaluation: best/model.zip or best/team/
SNAPSHOTS_DIR = "snapshots"  # snapshots/<steps>/: checkpoints along the way (train --snapshot-freq), run folders
STAGES_DIR = "stages"  # stages/<delta_d[_force_f]>/: a fine-tune's checkpoint at the end of each stage, run folders
EPISODES_CSV = "episodes.csv"
EVALUATIONS_CSV = "evaluations.csv"
EVALUATIONS_JSON = "evaluations.json"
EVALUATION_JSON = "evaluation.json"
TB_DIR = "tb"


class RunError(ConfigError):
    """A run folder is missing, incomplete, or not readable by this version (printed as one line)."""


@dataclass
class RunInfo:
    """A checked run folder.

    :param path: the folder.
    :param manifest: the content of ``run.json``.
    :param config: the content of ``config.json``.
    """

    path: Path
    manifest: dict[str, Any]
    config: dict[str, Any]

    @property
    def algo(self) -> str:
        return str(self.manifest["algo"])

    @property
    def kind(self) -> str:
        return ALGOS[self.algo]["kind"]

    @property
    def env(self) -> str:
        return str(self.manifest["env"])

    @property
    def backend(self) -> str:
        return str(self.manifest.get("backend", "mujoco"))

    @property
    def seed(self) -> int | None:
        return self.manifest.get("seed")

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return dict(self.config.get("env_kwargs") or {})

    @property
    def model_path(self) -> Path:
        return self.path / self.manifest["model"]

    @property
    def status(self) -> str:
        return str(self.manifest.get("status", "unknown"))

    @property
    def num_timesteps(self) -> int:
        return int(self.manifest.get("num_timesteps", 0))


def new_manifest(algo: str, env: str, backend: str, seed: int | None, timesteps: int, **extra: Any) -> dict[str, Any]:
    return {
        "format": RUN_FORMAT,
        "format_version": RUN_FORMAT_VERSION,
        "sb3_aen_version": __version__,
        "algo": algo,
        "env": env,
        "env_id": ENVS[env],
        "backend": backend,
        "seed": seed,
        "timesteps": int(timesteps),
        "num_timesteps": 0,
        "model": TEAM_DIR if ALGOS[algo]["kind"] == "team" else MODEL_ZIP,
        "status": "running",
        "created_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        **extra,
    }


def write_manifest(path: str | os.PathLike, manifest: dict[str, Any]) -> None:
    atomic_write_json(Path(path) / RUN_MANIFEST, manifest)


def read_run(path: str | os.PathLike, require_model: bool = True) -> RunInfo:  # noqa: C901 - one check per way a run folder can be wrong
    """Check and read a run folder; :class:`RunError` names what is wrong (missing files, other version...)."""
    path = Path(path)
    if not path.exists():
        raise RunError(f"run folder {path} does not exist")
    if not path.is_dir():
        raise RunError(f"{path} is not a run folder (expected a folder written by `sb3-aen train`)")
    manifest_file = path / RUN_MANIFEST
    if not manifest_file.is_file():
        raise RunError(f"{path} is not a run folder: {RUN_MANIFEST} is missing (was it written by `sb3-aen train`?)")
    try:
        manifest = read_json(manifest_file)
    except ValueError as exc:
        raise RunError(str(exc)) from None  # read_json names the file
    if not isinstance(manifest, dict) or manifest.get("format") != RUN_FORMAT:
        raise RunError(
            f"{manifest_file}: not an sb3-aen run manifest "
            f"(format={manifest.get('format') if isinstance(manifest, dict) else None!r})"
        )
    version = manifest.get("format_version")
    if version != RUN_FORMAT_VERSION:
        raise RunError(
            f"{path} comes from another sb3-aen version (sb3_aen {manifest.get('sb3_aen_version', '?')}, run format "
            f"{version}); this sb3-aen {__version__} reads run format {RUN_FORMAT_VERSION}"
        )
    for key in ("algo", "env", "model"):
        if key not in manifest:
            raise RunError(f"{manifest_file}: the key {key!r} is missing")
    if manifest["algo"] not in ALGOS:
        raise RunError(f"{manifest_file}: unknown algorithm {manifest['algo']!r}")
    if manifest["env"] not in ENVS:
        raise RunError(f"{manifest_file}: unknown env {manifest['env']!r}")
    config_file = path / CONFIG_JSON
    if not config_file.is_file():
        raise RunError(f"{path}: {CONFIG_JSON} is missing (the run's resolved config)")
    try:
        config = read_json(config_file)
    except ValueError as exc:
        raise RunError(str(exc)) from None
    _check_types(manifest_file, manifest, config_file, config)
    info = RunInfo(path=path, manifest=manifest, config=config)
    if require_model:
        check_model_files(info)
    return info


def _check_types(manifest_file: Path, manifest: dict, config_file: Path, config: Any) -> None:
    """The fields every command reads, of the types they are read as: a damaged folder is named in one line, not
    found out by an ``AttributeError`` three calls later."""
    if not isinstance(config, dict):
        raise RunError(f"{config_file}: expected a JSON object (the run's resolved config), got {type(config).__name__}")
    for key in ("env_kwargs", "hyperparams", "model_kwargs"):
        if config.get(key) is not None and not isinstance(config[key], dict):
            raise RunError(f"{config_file}: {key!r} must be an object, got {config[key]!r}")
    if not isinstance(manifest["model"], str) or not manifest["model"]:
        raise RunError(f"{manifest_file}: 'model' must be the checkpoint's file name, got {manifest['model']!r}")
    for key in ("num_timesteps", "timesteps"):
        value = manifest.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 0):
            raise RunError(f"{manifest_file}: {key!r} must be a whole number of steps, got {value!r}")


def check_model_files(info: RunInfo) -> None:
    model = info.model_path
    if info.kind == "team":
        team_manifest = model / "manifest.json"
        if not team_manifest.is_file():
            status = f" (status: {info.status})" if info.status != "complete" else ""
            raise RunError(f"{info.path}: the team checkpoint {TEAM_DIR}/manifest.json is missing{status}")
        try:
            team = read_json(team_manifest)
        except ValueError as exc:
            raise RunError(str(exc)) from None
        files = team.get("files") if isinstance(team, dict) else None
        if not isinstance(files, dict) or not all(isinstance(e, dict) and isinstance(e.get("model"), str)
                                                   for e in files.values()):
            raise RunError(f"{team_manifest}: not a team manifest (expected an object with 'files': agent -> "
                           f"{{'model': ...}}); the checkpoint is damaged: copy it again")
        missing = [entry["model"] for entry in files.values() if not (model / entry["model"]).is_file()]
        if missing or not files:
            raise RunError(f"{info.path}: the team checkpoint is missing {', '.join(missing) or 'its agent zips'}")
    elif not model.is_file():
        status = f" (status: {info.status})" if info.status != "complete" else ""
        raise RunError(f"{info.path}: the checkpoint {MODEL_ZIP} is missing{status}")


def run_folder_kind(path: str | os.PathLike) -> str | None:
    """``"run"`` (written by train / finetune), ``"share"`` (a copy by ``sb3-aen share``) or ``None`` (not a
    run folder, or one this version cannot read): the marker ``--overwrite`` checks before replacing a folder."""
    try:
        manifest = read_json(Path(path) / RUN_MANIFEST)
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or manifest.get("format") != RUN_FORMAT:
        return None
    return "share" if manifest.get("shared_copy") else "run"


def check_replaceable(target: str | os.PathLike, kind: str, protect: Sequence[str | os.PathLike] = ()) -> None:
    """Refuse (``RunError``) to replace ``target`` unless it is a folder of ``kind`` that sb3-aen wrote, and it
    neither is, contains, nor lies inside any of ``protect`` (e.g. the source of a copy).

    The rule of every writing command's ``--overwrite``: replace only what the same command wrote, never a
    parent, a sibling or another kind of folder.
    """
    target = Path(target)
    resolved = target.resolve()
    for other in protect:
        o = Path(other).resolve()
        if resolved == o or o.is_relative_to(resolved) or resolved.is_relative_to(o):
            raise RunError(f"{target} is, holds or lies inside {other}, which this command reads; choose another --out")
    found = run_folder_kind(target)
    if found != kind:
        what = {"run": "a run folder (sb3-aen train / finetune)", "share": "a copy written by sb3-aen share"}[kind]
        actual = {"run": "a run folder of sb3-aen train", "share": "a copy written by sb3-aen share"}.get(
            found or "", "not an sb3-aen folder of that kind")
        raise RunError(f"{target} is {actual}; --overwrite only replaces {what}. Choose another --out "
                       "or remove it yourself")
    _refuse_live(target)


def _refuse_live(target: Path) -> None:
    """A run another live process is training is never replaced: the two runs would mix in one folder (the trainer
    goes on writing its checkpoint and logs into whatever folder then has the name)."""
    from sb3_aen.workflows.locks import holder  # cycle: locks imports RunError from here

    live = holder(target)
    if live is not None:
        raise RunError(f"{target} is being trained by {live}; --overwrite never replaces a live run: wait for it to "
                       "finish or stop it (Ctrl-C leaves a resumable checkpoint), or choose another --out")


def check_run_out(out: Path, overwrite: bool, protect: Sequence[str | os.PathLike] = ()) -> bool:
    """Refuse (``RunError``) a run's ``--out`` that is not free: a file; a non-empty folder without ``overwrite``,
    or with it one that is not a run or whose run is live (:func:`check_replaceable`). Returns whether the run
    replaces an existing one. Called before anything is built, and again when the run folder is prepared."""
    if out.exists() and not out.is_dir():
        raise RunError(f"{out} exists and is not a folder")
    if not (out.is_dir() and any(out.iterdir())):
        return False
    if not overwrite:
        raise RunError(f"{out} already exists and is not empty; choose another --out or pass --overwrite")
    check_replaceable(out, "run", protect)
    return True


def prepare_run_dir(
    out_dir: str | os.PathLike, overwrite: bool = False, protect: Sequence[str | os.PathLike] = ()
) -> tuple[Path, Path]:
    """``(final, work)``: where the run ends up and where it is written meanwhile.

    A new folder is written in place (so TensorBoard can follow it). An existing non-empty folder is refused
    unless ``overwrite`` and it is a run folder (:func:`check_replaceable`); then the new run is written next to
    it and swapped in only when complete, so a failed or interrupted run never destroys the old one.
    """
    final = Path(out_dir)
    if check_run_out(final, overwrite, protect):
        work = final.with_name(f".{final.name}.partial-{os.getpid()}")
        if work.exists():
            shutil.rmtree(work)
        work.mkdir(parents=True)
        return final, work
    final.mkdir(parents=True, exist_ok=True)
    return final, final


def commit_run_dir(final: Path, work: Path) -> Path:
    """Move a run written in ``work`` into ``final`` (replacing the old run there). The old run's lock is held for
    the swap: a run another process started training there meanwhile is not replaced (``RunError``; the new run
    stays in ``work``)."""
    if work == final:
        return final
    from sb3_aen.workflows.locks import RunBusy, holder, run_lock  # cycle: locks imports RunError from here

    try:
        with run_lock(final):
            return replace_folder(work, final)
    except RunBusy:
        raise RunError(f"{final} is being trained by {holder(final) or 'another process'}, so the new run was not "
                       f"swapped in over it; the new run is kept in {work} (move it where you want it)") from None
