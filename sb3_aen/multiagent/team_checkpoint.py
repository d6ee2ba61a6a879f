"""Team checkpoints on disk: one ordinary SB3 zip per agent, optional replay buffers, and ``manifest.json``.

The format outlives any one version of the training loop: ``sb3-aen evaluate`` / ``export``, the rl-zoo3 team
zips and every team checkpoint already on disk read it. So it is written and read here, apart from
:class:`~sb3_aen.multiagent.Coordinator` (which keeps ``save`` / ``load`` / ``read_manifest`` as its public
methods and supplies the team's state). Layout of a checkpoint folder::

    agent_0.zip  agent_1.zip                     ordinary SB3 zips (TD3.load / AENTD3.load open them)
    agent_0_replay_buffer.pkl ...                with include_replay_buffers=True
    manifest.json                                agents, files, algorithm classes, partner order, layouts,
                                                 team/agent num_timesteps, seed, env class/name/factory/kwargs, versions

A checkpoint is written into a temporary sibling folder and renamed into place, so the folder is never
half-written: it is either the previous complete checkpoint or the new one.
"""

from __future__ import annotations

import importlib
import hashlib
import json
import os
import platform
import shutil
import sys
import time
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_aen.common.files import atomic_write, replace_folder, temp_folder

if TYPE_CHECKING:
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

MANIFEST = "manifest.json"
MANIFEST_FORMAT = "sb3_aen.team"
MANIFEST_VERSION = 1


def qualname(obj: type) -> str:
    """``"module:QualName"`` of a class, as the manifest records algorithm and env classes."""
    return f"{obj.__module__}:{obj.__qualname__}"


def import_qualname(path: str) -> Any:
    """The object a ``"module:QualName"`` string names (see :func:`qualname`; :func:`sb3_aen.registry.load_class`:
    an algorithm whose pip extra is missing says which to install, in one line)."""
    from sb3_aen.registry import load_class  # the table of algorithms (light: it names classes by strings)

    return load_class(path)


def versions() -> dict[str, str]:
    """Versions of Python and of the packages a checkpoint depends on."""
    out = {"python": platform.python_version()}
    for name in ("sb3_aen", "stable_baselines3", "torch", "gymnasium", "pettingzoo", "numpy"):
        try:
            mod = importlib.import_module(name)
            out[name] = str(getattr(mod, "__version__", "unknown"))
        except ImportError:  # pragma: no cover - all are dependencies
            pass
    return out


def safe_filename(agent: str) -> str:
    """An agent name made safe as a file stem (characters other than letters, digits, ``-_.`` become ``_``)."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in agent)
    return safe or "agent"


def env_record(env: Any) -> dict[str, Any]:
    """How to rebuild ``env``: its class, name, ``init_kwargs`` and module-level ``parallel_env`` factory (if any)."""
    base = getattr(env, "unwrapped", env)
    cls = type(base)
    record: dict[str, Any] = {
        "class": qualname(cls),
        "name": (getattr(base, "metadata", None) or {}).get("name"),
        "kwargs": getattr(base, "init_kwargs", None),
        "factory": None,
    }
    module = sys.modules.get(cls.__module__)
    if module is not None and callable(getattr(module, "parallel_env", None)):
        record["factory"] = f"{cls.__module__}:parallel_env"
    return record


def save_team(
    path: str | os.PathLike,
    models: Mapping[str, OffPolicyAlgorithm],
    *,
    partners: Mapping[str, list[str]],
    layouts: Mapping[str, dict[str, Any]],
    include_shared: bool,
    num_timesteps: int,
    episodes: int,
    seed: int | None,
    env: Any,
    include_replay_buffers: bool = False,
) -> Path:
    """Write a team checkpoint folder (replaced if it exists) atomically; see the module docstring.

    :param path: the checkpoint folder.
    :param models: ``{agent: model}`` in the team's agent order.
    :param partners: each agent's partners, in the order of its view.
    :param layouts: each agent's observation layout (``ObservationLayout.to_dict()``).
    :param include_shared: whether the views include the env's shared features.
    :param num_timesteps: the team's joint steps so far.
    :param episodes: the team's episodes so far.
    :param seed: the team's seed.
    :param env: the joint env (recorded so that :func:`load_team` can rebuild it).
    :param include_replay_buffers: also save each model's replay buffer (needed for an exact resume).
    :return: the checkpoint folder.
    """
    path = Path(path)
    tmp = temp_folder(path)
    try:
        files: dict[str, dict[str, str]] = {}
        stems: set[str] = set()
        for agent, model in models.items():
            stem = base = safe_filename(agent)
            k = 1
            while stem in stems:  # two agent names that sanitize alike ("a/b", "a_b")
                stem, k = f"{base}_{k}", k + 1
            stems.add(stem)
            entry = {"model": f"{stem}.zip"}
            model.save(tmp / entry["model"])
            # which file is whose: two agents' zips look alike (same spaces, same layout), so a swap or an edit of one
            # is only caught by its digest (verify_team_files)
            entry["sha256"] = sha256_of(tmp / entry["model"])
            if include_replay_buffers:
                entry["replay_buffer"] = f"{stem}_replay_buffer.pkl"
                model.save_replay_buffer(tmp / entry["replay_buffer"])
            files[agent] = entry
        manifest = {
            "format": MANIFEST_FORMAT,
            "format_version": MANIFEST_VERSION,
            "agents": list(models),
            "files": files,
            "algorithms": {a: qualname(type(m)) for a, m in models.items()},
            "algorithm_names": {a: type(m).__name__ for a, m in models.items()},
            "partners": dict(partners),
            "layouts": dict(layouts),
            "include_shared": include_shared,
            "num_timesteps": num_timesteps,
            "agent_num_timesteps": {a: int(m.num_timesteps) for a, m in models.items()},
            "episodes": episodes,
            "seed": seed,
            "env": env_record(env),
            "versions": versions(),
            "saved_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            # what each agent's actor reads ("own" / "local"; None for a learner without the option). Last: the
            # keys before it keep the order they have always been written in; older manifests lack it.
            "actor_views": {a: getattr(m, "actor_view", None) for a, m in models.items()},
        }
        atomic_write(tmp / MANIFEST, json.dumps(manifest, indent=2, default=str))  # last: it marks the folder complete
        replace_folder(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def sha256_of(path: Path) -> str:
    """The SHA-256 (hex) of a file, the digest the team manifest records per zip."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def verify_team_files(path: str | os.PathLike, manifest: Mapping[str, Any] | None = None) -> None:
    """Raise ``ValueError`` unless each agent's zip is the file the manifest recorded for that agent (its SHA-256):
    swapped ``left.zip`` / ``right.zip`` would otherwise load, evaluate and export as the other arm's policy.
    Manifests written before the digests were recorded are not checked."""
    path = Path(path)
    manifest = manifest if manifest is not None else read_manifest(path)
    digests = {a: e["sha256"] for a, e in manifest.get("files", {}).items() if e.get("sha256")}
    by_digest = {d: a for a, d in digests.items()}
    for agent, digest in digests.items():
        file = path / manifest["files"][agent]["model"]
        if not file.is_file():
            raise ValueError(f"{file}: the model of agent {agent!r} is missing")
        actual = sha256_of(file)
        if actual != digest:
            other = by_digest.get(actual)
            why = f"it is agent {other!r}'s model (swapped files?)" if other else "changed after the team was saved"
            raise ValueError(f"{file} is not agent {agent!r}'s model the manifest recorded: {why}")
    if digests:  # actor_views came before the digests: a manifest with digests has them
        _verify_actor_views(path, manifest, list(digests))


def _zip_actor_view(file: Path) -> Any:
    """The ``actor_view`` a model zip was saved with (None: a learner without the option)."""
    with zipfile.ZipFile(file) as zf:
        return json.loads(zf.read("data")).get("actor_view")


def _verify_actor_views(path: Path, manifest: Mapping[str, Any], agents: list[str]) -> None:
    """The manifest's ``actor_views`` must be what each (digest-checked) zip was saved with: export writes it into
    the deployment manifest, so an edited one would describe another actor than the one that runs."""
    views = manifest.get("actor_views")
    if not isinstance(views, Mapping):
        raise ValueError(f"{path / MANIFEST}: actor_views is missing or not a mapping of agents (got {views!r}); "
                         "the manifest was edited after the team was saved")
    for agent in agents:
        saved = _zip_actor_view(path / manifest["files"][agent]["model"])
        if views.get(agent) != saved:
            raise ValueError(f"{path / MANIFEST}: actor_views[{agent!r}] is {views.get(agent)!r} but agent {agent!r}'s "
                             f"model was saved with actor_view={saved!r}; the manifest was edited after the team was saved")


def read_manifest(path: str | os.PathLike) -> dict[str, Any]:
    """Read and check a team checkpoint's ``manifest.json``."""
    file = Path(path) / MANIFEST
    if not file.is_file():
        raise FileNotFoundError(f"{path} is not a team checkpoint: {MANIFEST} is missing")
    manifest = json.loads(file.read_text())
    if manifest.get("format") != MANIFEST_FORMAT:
        raise ValueError(f"{file}: not a {MANIFEST_FORMAT} manifest (format={manifest.get('format')!r})")
    if manifest.get("format_version", 0) > MANIFEST_VERSION:
        raise ValueError(
            f"{file}: format_version {manifest['format_version']} is newer than this sb3_aen reads ({MANIFEST_VERSION})"
        )
    return manifest


def load_team(
    path: str | os.PathLike,
    env: Any = None,
    device: str = "auto",
    load_replay_buffers: bool = True,
    custom_objects: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], Any, dict[str, BaseAlgorithm]]:
    """Read a team checkpoint: its manifest, the env (rebuilt from the manifest if ``env`` is None), the models.

    :param path: the checkpoint folder.
    :param env: the joint env; ``None`` rebuilds it from the manifest's env factory and kwargs, if known.
    :param device: torch device of the loaded models.
    :param load_replay_buffers: load the replay buffers saved with the checkpoint (if any).
    :param custom_objects: passed to each model's ``load``.
    :return: ``(manifest, env, {agent: model})``, the models in the manifest's agent order.
    """
    manifest = read_manifest(path)
    if env is None:
        rec = manifest.get("env") or {}
        if not rec.get("factory") or rec.get("kwargs") is None:
            raise ValueError(
                f"{path}: the manifest does not say how to rebuild the env (factory={rec.get('factory')!r}); pass env="
            )
        env = import_qualname(rec["factory"])(**rec["kwargs"])
    env_agents = list(getattr(env, "possible_agents", []) or [])
    if sorted(env_agents) != sorted(manifest["agents"]):
        missing = [a for a in manifest["agents"] if a not in env_agents]
        extra = [a for a in env_agents if a not in manifest["agents"]]
        raise ValueError(
            f"the env's agents {env_agents} do not match the checkpoint's {manifest['agents']}: "
            f"missing from env {missing}, not in checkpoint {extra}"
        )
    verify_team_files(path, manifest)
    models = {}
    for agent in manifest["agents"]:
        algo = import_qualname(manifest["algorithms"][agent])
        entry = manifest["files"][agent]
        model = algo.load(Path(path) / entry["model"], env=None, device=device, custom_objects=custom_objects)
        if load_replay_buffers and entry.get("replay_buffer"):
            model.load_replay_buffer(Path(path) / entry["replay_buffer"])
        models[agent] = model
    return manifest, env, models
