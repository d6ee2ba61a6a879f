"""Export SB3 / AEN-TD3 actors as ONNX + JSON manifest, for the torch-free controller in :mod:`sb3_aen.deploy`.

The graph is the deterministic actor followed by SB3's action rescale, so for a raw observation ``obs``
it computes exactly what ``model.predict(obs, deterministic=True)`` returns::

    action = low + 0.5 * (actor(obs) + 1) * (high - low)      # SB3's unscale_action, in the graph

(for a policy without ``squash_output`` the rescale is skipped); the graph then clamps to ``[low, high]``,
which changes nothing but float rounding (at most one ulp) and lets the controller rely on the bounds.
Observation normalisation (``VecNormalize`` statistics) is *not* in the graph: it is written to the
manifest and applied in numpy by :class:`sb3_aen.deploy.OnnxPolicy`, so that the numbers stay visible
and can be checked against the training run.

Every export is written to a temporary folder next to the destination and renamed into place, so a
crash or Ctrl-C never leaves a half-written export, and an existing export is only replaced when
``overwrite=True``.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import pickle
import platform
import shutil
import warnings
import zipfile
from collections.abc import Mapping, Sequence
from datetime import datetime, UTC
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch as th
from gymnasium import spaces
from torch import nn

from sb3_aen.deploy.force import validate_force_limit_n
from sb3_aen.deploy.manifest import FORMAT as MANIFEST_FORMAT
from sb3_aen.deploy.manifest import (
    LIFT_ACTUATED_JOINTS,
    MANIFEST_NAME,
    UR_JOINTS,
    Field,
    Manifest,
    Normalization,
    PolicyEntry,
    sha256_file,
)
from sb3_aen.deploy.outputs import is_leftover as is_deploy_leftover
from sb3_aen.deploy.policy import OnnxPolicy
from sb3_aen import registry
from sb3_aen.common.files import replace_folder, temp_folder
from sb3_aen.common.imports import import_object
from sb3_aen.version import __version__

DEFAULT_OPSET = 17
PARITY_ATOL = 1e-5

# Policy module (as SB3 records it in a zip's "data") -> "module:Class" of the algorithm that loads it; the
# entries of sb3_aen.registry whose policy is ours are added by _algos_by_policy_module.
_ALGOS_BY_POLICY_MODULE = {
    "stable_baselines3.td3.policies": "stable_baselines3:TD3",
    "stable_baselines3.sac.policies": "stable_baselines3:SAC",
    "sb3_contrib.tqc.policies": "sb3_contrib:TQC",
}


def _algos_by_policy_module() -> dict[str, str]:
    table = dict(_ALGOS_BY_POLICY_MODULE)
    for spec in registry.REGISTRY:
        try:
            module = spec.load().policy_aliases["MlpPolicy"].__module__
        except (ImportError, AttributeError, KeyError):
            continue
        if module.startswith("sb3_aen."):
            table.setdefault(module, spec.cls)
    return table


class ExportError(ValueError):
    """The checkpoint cannot be exported (unsupported model, bad fields, destination exists...)."""


class _DeterministicActor(nn.Module):
    """actor(obs) followed by SB3's ``unscale_action`` (or clip), as one traceable module."""

    low: th.Tensor  # buffers, registered in __init__
    high: th.Tensor

    def __init__(self, policy: Any) -> None:
        super().__init__()
        self.policy = policy
        space = policy.action_space
        self.squash = bool(policy.squash_output)
        self.register_buffer("low", th.as_tensor(space.low, dtype=th.float32))
        self.register_buffer("high", th.as_tensor(space.high, dtype=th.float32))

    def forward(self, obs: th.Tensor) -> th.Tensor:
        # _predict(deterministic=True) is actor(obs) for TD3/AENTD3 and tanh(mean) for SAC/TQC.
        a = self.policy._predict(obs, deterministic=True)
        if self.squash:
            a = self.low + 0.5 * (a + 1.0) * (self.high - self.low)
        # Clamp in both cases: float rounding of the rescale can land 1 ulp outside the bounds, and a
        # controller must be able to rely on the bounds exactly (predict differs by that ulp at most).
        return th.maximum(th.minimum(a, self.high), self.low)


def _import(spec: str) -> Any:
    module = spec.partition(":")[0]
    try:
        return import_object(spec)
    except ImportError as exc:
        raise ExportError(f"loading this checkpoint needs {module} ({exc})") from None


def algorithm_of_zip(path: str | Path) -> Any:
    """The SB3 algorithm class that saved ``path``, read from the zip's ``data`` (no unpickling)."""
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError) as exc:
        raise ExportError(f"{path}: not an SB3 checkpoint zip ({exc})") from None
    module = data.get("policy_class", {}).get("__module__", "")
    table = _algos_by_policy_module()
    if module not in table:
        # the class names as the registry spells them: naming AENTQC must not need sb3-contrib installed
        team = [spec.cls.rpartition(":")[2] for spec in registry.REGISTRY if spec.kind == registry.TEAM]
        ours = ", ".join(dict.fromkeys(team))
        raise ExportError(
            f"{path}: policy from '{module}' is not exportable (supported: TD3, DDPG, SAC, TQC, {ours}); "
            "pass algo= to load it with a specific class")
    return _import(table[module])


def load_model(source: Any, algo: Any = None) -> tuple[Any, Path | None]:
    """``(model, zip_path)`` from a model object or a zip path (``zip_path`` is None for a model)."""
    if not isinstance(source, (str, os.PathLike)):
        if not hasattr(source, "policy"):
            raise ExportError(f"expected an SB3 model or a zip path, got {type(source).__name__}")
        return source, None
    path = Path(source)
    if not path.is_file():
        raise ExportError(f"{path}: no such checkpoint file")
    cls = algo or algorithm_of_zip(path)
    try:
        return cls.load(path, device="cpu"), path
    except Exception as exc:  # torch/zipfile/pickle errors of a damaged file: name the file, not the internals
        text = " ".join(str(exc).split()).split(". ")[0][:200]  # the first sentence says what failed
        raise ExportError(
            f"{path}: cannot load this {getattr(cls, '__name__', 'SB3')} checkpoint ({type(exc).__name__}: {text}); "
            "the zip or its policy.pth is damaged or incomplete: copy it again or re-save the model") from None


def _check_spaces(policy: Any, where: str) -> tuple[int, int]:
    obs_space, act_space = policy.observation_space, policy.action_space
    if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
        raise ExportError(f"{where}: only flat Box observations can be exported, got {obs_space}")
    if not isinstance(act_space, spaces.Box) or len(act_space.shape) != 1:
        raise ExportError(f"{where}: only flat Box actions can be exported, got {act_space}")
    if not (np.all(np.isfinite(act_space.low)) and np.all(np.isfinite(act_space.high))):
        raise ExportError(f"{where}: action bounds must be finite, got {act_space}")
    return int(obs_space.shape[0]), int(act_space.shape[0])


def _coerce_fields(fields: Sequence[Any] | None, default_name: str, dim: int, where: str) -> tuple[Field, ...]:
    if fields is None:
        return (Field(default_name, dim),)
    out = []
    for f in fields:
        if isinstance(f, Field):
            out.append(f)
        elif isinstance(f, Mapping):
            out.append(Field.from_dict(f, where))
        elif isinstance(f, Sequence) and len(f) == 2:
            out.append(Field(str(f[0]), int(f[1])))
        else:
            raise ExportError(f"{where}: {f!r} is not a Field, a dict or a (name, size) pair")
    total = sum(f.size for f in out)
    if total != dim:
        raise ExportError(f"{where}: field sizes sum to {total}, but the model's vector has {dim} entries")
    return tuple(out)


def lift_fields(
    agent: str | None, agents: Sequence[str], obs_dim: int, action_dim: int
) -> tuple[tuple[Field, ...], tuple[Field, ...]]:
    """Observation and action fields of the two-arm lift (any number of arms).

    :param agent: the agent whose view this is (own joints first, then the partners in ``agents``
        order, then shared features), or ``None`` for a centralized policy over all arms.
    :param agents: all arms, in ``possible_agents`` order.
    """
    own = [agent] if agent is not None else list(agents)
    order = own + [a for a in agents if a not in own]
    njoint = len(UR_JOINTS)
    shared = obs_dim - njoint * len(order)
    if shared < 0 or action_dim != len(LIFT_ACTUATED_JOINTS) * len(own):
        raise ExportError(
            f"a {obs_dim}-observation / {action_dim}-action model does not look like the two-arm lift "
            f"({'agent ' + agent if agent else 'centralized'}: expected {njoint} joint angles per arm "
            f"and {len(LIFT_ACTUATED_JOINTS)} velocities per commanded arm); pass observation_fields/action_fields")
    obs = [Field(f"{a}.q", njoint) for a in order]
    if shared:
        obs.append(Field("shared", shared))
    act = [Field(f"{a}.qd", len(LIFT_ACTUATED_JOINTS), arm=a, joints=LIFT_ACTUATED_JOINTS) for a in own]
    return tuple(obs), tuple(act)


def _normalization(vec_normalize: Any, obs_dim: int) -> Normalization | None:
    if vec_normalize is None:
        return None
    if isinstance(vec_normalize, (str, os.PathLike)):
        from stable_baselines3.common.vec_env import VecNormalize  # heavy: SB3 (importing sb3_aen.export loads torch only)

        path = vec_normalize
        try:
            with open(path, "rb") as f:
                vec_normalize = pickle.load(f)  # export side only: the controller never unpickles
        except Exception as exc:
            text = " ".join(str(exc).split())[:200]
            raise ExportError(f"{path}: cannot read the VecNormalize statistics ({type(exc).__name__}: {text}); "
                              "the file is damaged: copy it again or save the statistics again") from None
        if not isinstance(vec_normalize, VecNormalize):
            raise ExportError(f"{path} is not a VecNormalize pickle")
    if not getattr(vec_normalize, "norm_obs", False):
        return None
    rms = vec_normalize.obs_rms
    if np.shape(rms.mean) != (obs_dim,):
        raise ExportError(f"VecNormalize statistics have shape {np.shape(rms.mean)}, the model observes {obs_dim}")
    return Normalization(mean=np.asarray(rms.mean, dtype=np.float64), var=np.asarray(rms.var, dtype=np.float64),
                         epsilon=float(vec_normalize.epsilon), clip=float(vec_normalize.clip_obs))


def _export_onnx(model: Any, path: Path, obs_dim: int, opset: int) -> None:
    module = _DeterministicActor(model.policy).to("cpu").eval()
    model.policy.set_training_mode(False)
    dummy = th.zeros(1, obs_dim, dtype=th.float32)
    with warnings.catch_warnings():
        # The TorchScript exporter is deprecated in favour of the dynamo one, which needs onnxscript;
        # for a static MLP both give the same graph, and this one has no extra dependency.
        warnings.simplefilter("ignore")
        with th.no_grad():
            th.onnx.export(module, (dummy,), str(path), input_names=["obs"], output_names=["action"],
                           dynamic_axes={"obs": {0: "batch"}, "action": {0: "batch"}},
                           opset_version=opset, dynamo=False)
    import onnx  # optional: onnx (the export extra)

    onnx.checker.check_model(str(path))


def check_parity(model: Any, folder: Path, name: str, n: int = 512, seed: int = 0,
                 vec_normalize: Any = None, atol: float = PARITY_ATOL) -> float:
    """Largest |onnx - model.predict| over ``n`` random observations; raise if above ``atol``.

    Observations are drawn from the observation space where it is bounded and from a wide normal
    where it is not, so saturated and unsaturated tanh regions are both exercised.
    """
    space = model.policy.observation_space
    rng = np.random.default_rng(seed)
    low = np.where(np.isfinite(space.low), space.low, -10.0)
    high = np.where(np.isfinite(space.high), space.high, 10.0)
    obs = rng.uniform(low, high, size=(n, space.shape[0])).astype(np.float32)
    policy = OnnxPolicy.from_folder(folder, name)
    got = policy.predict(obs)
    # exported with vec_normalize: the entry has its statistics
    model_obs = obs if vec_normalize is None else cast(Normalization, policy.entry.normalization).apply(obs)
    want, _ = model.predict(model_obs, deterministic=True)
    err = float(np.max(np.abs(got - want)))
    if not err <= atol:
        raise ExportError(f"parity check failed for '{name}': ONNX and model.predict differ by {err:.3g} > {atol}")
    return err


def _versions(opset: int) -> dict[str, Any]:
    import onnx  # optional: onnx (the export extra)
    import stable_baselines3  # heavy: SB3 (importing sb3_aen.export loads torch only)

    return {"sb3_aen": __version__, "torch": th.__version__, "stable_baselines3": stable_baselines3.__version__,
            "onnx": onnx.__version__, "onnx_opset": opset, "numpy": np.__version__,
            "python": platform.python_version()}


def _export_files(folder: Path) -> set[str] | None:
    """Names an earlier export wrote into ``folder`` (its manifest and the graphs it names), or ``None`` when
    ``folder`` holds no export manifest (a team checkpoint also has a ``manifest.json``, of another format)."""
    try:
        data = json.loads((folder / MANIFEST_NAME).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        return None
    graphs = cast(set[str],  # the onnx entries that are strings
                  {p.get("onnx") for p in data.get("policies", []) if isinstance(p, dict) and isinstance(p.get("onnx"), str)})
    return {MANIFEST_NAME, *graphs}


def _atomic_folder(out_dir: str | Path, overwrite: bool, sources: Sequence[str | Path] = ()) -> tuple[Path, Path]:
    out = Path(out_dir).absolute()
    for src in sources:  # never write over (or around) what is being exported
        s = Path(src).resolve()
        r = out.resolve()
        if r == s or s.is_relative_to(r):
            raise ExportError(f"{out} is or holds the checkpoint {src} being exported; choose another --out")
    if out.exists() and not overwrite:
        raise ExportError(f"{out} already exists; pass overwrite=True (--overwrite) to replace it")
    if out.exists() and _export_files(out) is None:
        # Refuse to delete a folder that is not an earlier export (a team checkpoint, a run...): it may hold anything.
        raise ExportError(f"{out} exists and is not an sb3-aen export folder; --overwrite only replaces an earlier "
                          "export. Choose another destination")
    return out, temp_folder(out)


def _commit_folder(tmp: Path, out: Path) -> None:
    """Swap the new export in. What the old export folder held besides the export itself (``deploy_runs/``,
    a user's notes) is moved into the new one first: re-exporting replaces only what export wrote. What a killed
    deploy left there (its temporary log folders) is not carried over: it goes with the old folder."""
    if out.exists():
        written = _export_files(out) or set()
        for entry in out.iterdir():
            if entry.name not in written and not (tmp / entry.name).exists() and not is_deploy_leftover(entry):
                os.replace(entry, tmp / entry.name)
    replace_folder(tmp, out)


def _entry(model: Any, zip_path: Path | None, name: str, onnx_file: str, folder: Path,
           observation_fields: Any, action_fields: Any, vec_normalize: Any) -> PolicyEntry:
    obs_dim, act_dim = _check_spaces(model.policy, name)
    ofields = _coerce_fields(observation_fields, "obs", obs_dim, f"policy '{name}' observation_fields")
    afields = _coerce_fields(action_fields, "action", act_dim, f"policy '{name}' action_fields")
    layout = getattr(model, "observation_layout", None)
    if layout is not None and hasattr(layout, "to_dict"):
        layout = layout.to_dict()
    source: dict[str, Any] = {"algorithm": type(model).__name__, "num_timesteps": int(getattr(model, "num_timesteps", 0))}
    if zip_path is not None:
        source.update(file=zip_path.name, sha256=sha256_file(zip_path))
    space = model.policy.action_space
    return PolicyEntry(
        name=name, onnx=onnx_file, observation_fields=ofields, action_fields=afields,
        action_low=np.asarray(space.low, dtype=np.float64), action_high=np.asarray(space.high, dtype=np.float64),
        layout=layout, normalization=_normalization(vec_normalize, obs_dim), source=source,
        onnx_sha256=sha256_file(folder / onnx_file),
        # what the actor inside the graph reads (the graph takes the whole observation either way)
        actor_view=getattr(model, "actor_view", None) if layout is not None else None)


def _check_whole_team(name: str, model: Any, agents: list[str]) -> None:
    """Refuse lift fields for an agent exported without its partners.

    The team's arm order is the member names, so one agent alone would be a one-arm "team": its
    partner's joint angles would be labelled ``shared`` (which no robot state provides), only its own
    arm would be commanded, and the deploy side, which runs an export folder as the whole controller,
    could never drive the lift with it.
    """
    layout = getattr(model, "observation_layout", None)  # AENTD3 keeps the dict form; its policy the object
    partners = layout.get("partners") if isinstance(layout, Mapping) else getattr(layout, "partners", None)
    n_partners = None if partners is None else len(partners)
    if len(agents) >= 2 and n_partners in (None, len(agents) - 1):
        return
    seen = "" if n_partners is None else f" (its observation holds {n_partners} partner(s))"
    raise ExportError(
        f"policy '{name}' is one agent of a team{seen}, but the export holds only {agents}: export the whole team "
        "into one folder (export_team({'left': 'left.zip', 'right': 'right.zip'}, ...), or `sb3-aen export` of the "
        "team folder), or export it with generic fields (fields='generic') as a graph that cannot drive a robot")


FIELDS = ("auto", "two_arm_lift", "generic")
"""The ``fields`` :func:`export_team` takes by name, the choices of ``sb3-aen export --fields`` ("generic" is
``fields=None``)."""


def _member_fields(name: str, fields: Any, agents: list[str], obs_dim: int, act_dim: int,
                   model: Any = None) -> tuple[Any, Any]:
    """``(observation_fields, action_fields)`` of member ``name`` under :func:`export_team`'s ``fields``."""
    if fields is None or (isinstance(fields, str) and fields == "generic"):
        return None, None
    if isinstance(fields, str) and fields in ("two_arm_lift", "auto"):
        try:
            out = lift_fields(None if name == "team" else name, agents, obs_dim, act_dim)
        except ExportError:
            if fields == "two_arm_lift":
                raise
            return None, None  # "auto": not shaped like the lift, export generic fields
        if name != "team":
            _check_whole_team(name, model, agents)
        return out
    if isinstance(fields, Mapping):
        return fields.get(name, (None, None))
    raise ExportError(f"fields must be {', '.join(repr(f) for f in FIELDS)} (the choices of `sb3-aen export --fields`; "
                      f"'generic' is None), or a mapping name -> (observation_fields, action_fields), got {fields!r}")


def team_members(folder: str | os.PathLike) -> dict[str, Path]:
    """``{agent: zip}`` of a team checkpoint folder (what ``Coordinator.save`` writes), in the team's agent order,
    read from its ``manifest.json``: the agents may have any names (``a.zip``, ``b.zip``; ``left.zip``, ...)."""
    from sb3_aen.multiagent import team_checkpoint as team_ckpt  # the team format's one reader

    folder = Path(folder)
    try:
        manifest = team_ckpt.read_manifest(folder)
        return {agent: folder / manifest["files"][agent]["model"] for agent in manifest["agents"]}
    except FileNotFoundError as exc:
        raise ExportError(f"{exc}; pass a team folder (Coordinator.save / sb3-aen train output) or a mapping "
                          "{agent: zip}") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise ExportError(f"{folder / team_ckpt.MANIFEST}: not a readable team manifest ({exc})") from None


def _check_team_files(members: Mapping[str, Any]) -> None:
    """Members that are the zips of a team checkpoint (``team/manifest.json`` beside them) must be the files its
    manifest recorded for those agents: a swapped ``left.zip`` / ``right.zip`` would export each arm's policy onto
    the other arm."""
    from sb3_aen.multiagent import team_checkpoint as team_ckpt  # the team format's one reader

    folders = {Path(src).parent for src in members.values() if isinstance(src, (str, os.PathLike))}
    for folder in folders:
        try:
            manifest = team_ckpt.read_manifest(folder)
        except (FileNotFoundError, ValueError):
            continue  # not a team checkpoint folder
        try:
            team_ckpt.verify_team_files(folder, manifest)
        except ValueError as exc:
            raise ExportError(str(exc)) from None
        files = {e["model"]: a for a, e in manifest.get("files", {}).items()}
        for name, src in members.items():
            if isinstance(src, (str, os.PathLike)) and Path(src).parent == folder:
                owner = files.get(Path(src).name)
                if owner is not None and owner != name:
                    raise ExportError(
                        f"{src} is the model of agent {owner!r} in {folder}/manifest.json, not of {name!r}: export it "
                        f"as {owner!r} ({{{owner!r}: {str(src)!r}}}) or export the team folder "
                        f"(export_team({str(folder)!r}, ...), `sb3-aen export {folder}`)")


def export_team(
    members: Mapping[str, Any] | str | os.PathLike,
    out_dir: str | Path,
    *,
    policy_rate_hz: float = 4.0,
    fields: Mapping[str, tuple[Sequence[Any] | None, Sequence[Any] | None]] | str | None = None,
    arms: Mapping[str, Sequence[str]] | None = None,
    vec_normalize: Mapping[str, Any] | None = None,
    algo: Any = None,
    overwrite: bool = False,
    opset: int = DEFAULT_OPSET,
    parity_samples: int = 512,
    extra: Mapping[str, Any] | None = None,
    force_limit_n: float | None = None,
) -> Path:
    """Export several policies (a decentralized team, or one centralized policy) into one folder.

    :param members: a team checkpoint folder (``Coordinator.save``'s, or a run's ``team/``: every agent, of any
        name, in the team's order; :func:`team_members`), or policy name -> model or zip path, e.g.
        ``{"left": "left.zip", "right": "right.zip"}``; the name ``"team"`` with one member is a centralized
        policy over all arms.
    :param out_dir: destination folder (created atomically).
    :param policy_rate_hz: the control frequency the policies were trained at.
    :param fields: what ``sb3-aen export --fields`` takes: ``"two_arm_lift"`` to derive robot fields for the lift
        task (arms = the member names, or ``left``/``right`` for a centralized policy), ``"auto"`` for those where
        the shapes fit and generic fields otherwise, ``"generic"`` (or ``None``) for generic ``obs``/``action``
        fields (exported policies then cannot drive a robot: any env's team); or name ->
        ``(observation_fields, action_fields)``.
    :param arms: arm name -> joint names (default UR5e joints for every arm the fields command).
    :param vec_normalize: name -> ``VecNormalize`` (or its pickle path) for policies trained with one.
    :param algo: algorithm class to load zips with (default: read from the zip).
    :param overwrite: replace an existing export folder.
    :param opset: ONNX opset.
    :param parity_samples: random observations for the parity check (0 skips it).
    :param extra: free-form metadata stored in the manifest.
    :param force_limit_n: the force limit (N) the controller enforces by default (``manifest.force_limit_n``);
        ``None``: none.
    :return: the export folder.
    """
    if isinstance(members, (str, os.PathLike)):
        members = team_members(members)
    if not members:
        raise ExportError("nothing to export: no members given")
    if isinstance(policy_rate_hz, bool) or not isinstance(policy_rate_hz, numbers.Real) \
            or not (math.isfinite(policy_rate_hz) and policy_rate_hz > 0):
        raise ExportError(f"policy_rate_hz must be a positive, finite number of Hz, got {policy_rate_hz!r}")
    try:
        force_limit_n = validate_force_limit_n(force_limit_n)
    except ValueError as exc:
        raise ExportError(str(exc)) from None
    _check_team_files(members)
    out, tmp = _atomic_folder(out_dir, overwrite, sources=[s for s in members.values() if isinstance(s, (str, Path))])
    try:
        loaded = {name: load_model(src, algo) for name, src in members.items()}
        entries = []
        agents = [n for n in members if n != "team"] or ["left", "right"]
        for name, (model, zip_path) in loaded.items():
            obs_dim, act_dim = _check_spaces(model.policy, name)
            ofields, afields = _member_fields(name, fields, agents, obs_dim, act_dim, model)
            onnx_file = f"{name}.onnx"
            _export_onnx(model, tmp / onnx_file, obs_dim, opset)
            vn = (vec_normalize or {}).get(name)
            entries.append(_entry(model, zip_path, name, onnx_file, tmp, ofields, afields, vn))
        commanded = {f.arm for e in entries for f in e.action_fields if f.arm is not None}
        arm_joints = {a: {"joints": list((arms or {}).get(a, UR_JOINTS))} for a in sorted(commanded)}
        meta = {"exported_at": datetime.now(UTC).isoformat(timespec="seconds"), **dict(extra or {})}
        manifest = Manifest(policies=tuple(entries), policy_rate_hz=float(policy_rate_hz), arms=arm_joints,
                            versions=_versions(opset), extra=meta, force_limit_n=force_limit_n)
        manifest.write(tmp)
        if parity_samples:
            for name, (model, _) in loaded.items():
                check_parity(model, tmp, name, n=parity_samples, vec_normalize=(vec_normalize or {}).get(name))
        _commit_folder(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def export_policy(
    zip_path_or_model: Any,
    out_dir: str | Path,
    *,
    name: str = "policy",
    policy_rate_hz: float = 4.0,
    observation_fields: Sequence[Any] | None = None,
    action_fields: Sequence[Any] | None = None,
    arms: Mapping[str, Sequence[str]] | None = None,
    vec_normalize: Any = None,
    algo: Any = None,
    overwrite: bool = False,
    opset: int = DEFAULT_OPSET,
    parity_samples: int = 512,
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Export one policy (SB3 TD3/DDPG/SAC/TQC or :class:`sb3_aen.AENTD3`) to ``out_dir``.

    Writes ``<name>.onnx`` (input ``obs``: float32 ``(batch, obs_dim)``, the model's full observation;
    output ``action``: float32 ``(batch, action_dim)`` in the env's units) and ``manifest.json``, then
    checks that onnxruntime reproduces ``model.predict(obs, deterministic=True)`` within 1e-5.

    :param zip_path_or_model: a zip checkpoint or a loaded model.
    :param out_dir: destination folder (created atomically; see ``overwrite``).
    :param name: policy name in the manifest (an agent name such as ``"left"``, or ``"team"``).
    :param policy_rate_hz: the control frequency the policy was trained at (4 Hz for the lift).
    :param observation_fields: named segments of the observation (``[("left.q", 6), ("right.q", 6)]``),
        or ``"two_arm_lift"`` together with ``action_fields=None`` to derive them for the lift.
    :param action_fields: named segments of the action, with the arm and joints they command.
    :param arms: arm name -> joint names (default: UR5e joints).
    :param vec_normalize: ``VecNormalize`` (or its pickle path) the policy was trained behind.
    :param algo: algorithm class to load a zip with (default: read from the zip).
    :param overwrite: replace an existing export folder.
    :param opset: ONNX opset.
    :param parity_samples: random observations for the parity check (0 skips it).
    :param extra: free-form metadata stored in the manifest.
    :return: the export folder.
    """
    if observation_fields == "two_arm_lift":
        fields: Any = "two_arm_lift"
    else:
        fields = {name: (observation_fields, action_fields)}
    return export_team({name: zip_path_or_model}, out_dir, policy_rate_hz=policy_rate_hz, fields=fields, arms=arms,
                       vec_normalize=None if vec_normalize is None else {name: vec_normalize}, algo=algo,
                       overwrite=overwrite, opset=opset, parity_samples=parity_samples, extra=extra)
