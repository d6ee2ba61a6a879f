"""The exported-policy manifest: what a controller needs to run a policy without torch, SB3 or pickle.

An export folder holds one ONNX file per policy and one ``manifest.json``. The manifest says, for every
policy, how to build its input from the measured robot state (observation fields, in order), how to
split its output into joint-velocity commands (action fields, in order), the action bounds, the
observation normalisation if the policy was trained behind ``VecNormalize``, the rate the policy was
trained at, and where it came from (the source zip's SHA-256 and the library versions).

This module is the single definition of that format: :mod:`sb3_aen.export` writes it, the controller
in :mod:`sb3_aen.deploy` reads it. It needs only the standard library and numpy.

Example (one AEN-TD3 agent of a two-arm team; ``team`` exports list one entry per agent)::

    {
      "format": "sb3-aen-policy", "schema_version": 1, "policy_rate_hz": 4.0,
      "arms": {"left": {"joints": ["shoulder_pan", "shoulder_lift", "elbow",
                                   "wrist_1", "wrist_2", "wrist_3"]}, ...},
      "policies": [{
        "name": "left", "onnx": "left.onnx", "onnx_sha256": "...",
        "observation": {"fields": [{"name": "left.q", "size": 6}, {"name": "right.q", "size": 6}],
                        "layout": {"own": [[0, 6]], "partners": [[6, 12]], "shared": []},
                        "actor_view": "own", "normalization": null},
        "action": {"low": [-0.04, -0.04, -0.04], "high": [0.04, 0.04, 0.04],
                   "fields": [{"name": "left.qd", "size": 3, "arm": "left",
                               "joints": ["shoulder_lift", "elbow", "wrist_1"]}]},
        "source": {"file": "left.zip", "sha256": "...", "algorithm": "AENTD3"}
      }],
      "versions": {"sb3_aen": "...", "torch": "...", "stable_baselines3": "...", "onnx_opset": 17}
    }
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "sb3-aen-policy"
SCHEMA_VERSION = 1
MANIFEST_NAME = "manifest.json"

#: UR5e joint order, as ``getActualQ()`` and robosuite's ``robot*_joint1..6`` both report it.
UR_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
#: The three joints with parallel horizontal axes that the two-arm lift actuates (paper section 3.1).
LIFT_ACTUATED_JOINTS = ("shoulder_lift", "elbow", "wrist_1")
#: What an AEN agent's actor reads of its input (sb3_aen's ``actor_view``): "own" = the layout's own slice,
#: "local" = the whole input. The ONNX graph takes the whole input either way; this records which it uses.
ACTOR_VIEWS = ("own", "local")


class ManifestError(ValueError):
    """A manifest (or an export folder) is missing, malformed, or inconsistent; the message says where."""


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file, read in chunks so large checkpoints do not load into memory."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def _require(data: Mapping[str, Any], key: str, where: str) -> Any:
    if not isinstance(data, Mapping):
        raise ManifestError(f"{where}: expected an object, got {type(data).__name__}")
    if key not in data:
        raise ManifestError(f"{where}: missing key '{key}'")
    return data[key]


def _is_number(value: Any) -> bool:
    """A JSON number: int or float, never a bool (``True`` is an int in Python, not a number here)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _positive_number(value: Any, where: str) -> float:
    if not (_is_number(value) and math.isfinite(value) and value > 0):
        raise ManifestError(f"{where}: expected a positive finite number, got {value!r}")
    return float(value)


def _list(value: Any, where: str) -> list[Any]:
    if not isinstance(value, list):
        raise ManifestError(f"{where}: expected a list, got {type(value).__name__}")
    return value


def _mapping(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ManifestError(f"{where}: expected an object, got {type(value).__name__}")
    return value


def _name(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value:
        raise ManifestError(f"{where}: expected a non-empty string, got {value!r}")
    return value


def _float_list(value: Any, where: str, size: int | None = None) -> list[float]:
    """A list of finite numbers (bools, strings and NaN/Infinity are refused, not converted)."""
    for i, v in enumerate(_list(value, where)):
        if not (_is_number(v) and math.isfinite(v)):
            raise ManifestError(f"{where}[{i}]: expected a finite number, got {v!r}")
    if size is not None and len(value) != size:
        raise ManifestError(f"{where}: expected {size} numbers, got {len(value)}")
    return [float(v) for v in value]


@dataclass(frozen=True)
class Field:
    """A named, contiguous segment of a policy's observation or action vector.

    Observation field names are robot-state signals: ``"<arm>.q"`` (that arm's joint angles) or an
    extra such as ``"pot_height"``. Action fields name the arm they command and which of its joints.

    :param name: signal name.
    :param size: number of entries.
    :param arm: for action fields, the arm the velocities go to.
    :param joints: for action fields, the joints (names from the arm's joint list) in vector order.
    """

    name: str
    size: int
    arm: str | None = None
    joints: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name, "size": self.size}
        if self.arm is not None:
            out["arm"] = self.arm
        if self.joints:
            out["joints"] = list(self.joints)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str) -> Field:
        name = _name(_require(data, "name", where), f"{where}.name")
        size = _require(data, "size", where)
        if not isinstance(size, int) or isinstance(size, bool) or size <= 0:
            raise ManifestError(f"{where}.size: expected a positive integer, got {size!r}")
        arm = data.get("arm")
        if arm is not None:
            _name(arm, f"{where}.arm")
        joints = tuple(_name(j, f"{where}.joints[{i}]") for i, j in enumerate(_list(data.get("joints", []),
                                                                                      f"{where}.joints")))
        if joints and len(joints) != size:
            raise ManifestError(f"{where}: {len(joints)} joints named for a field of size {size}")
        return cls(name=name, size=size, arm=arm, joints=joints)


@dataclass(frozen=True)
class Normalization:
    """``VecNormalize``-style observation normalisation: ``clip((obs - mean) / sqrt(var + eps), +-clip)``."""

    mean: np.ndarray
    var: np.ndarray
    epsilon: float
    clip: float

    def apply(self, obs: np.ndarray) -> np.ndarray:
        # Same float32 arithmetic as SB3's VecNormalize.normalize_obs, so parity holds to float precision.
        return np.clip((obs - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip, self.clip).astype(np.float32)

    def to_dict(self) -> dict[str, Any]:
        return {"mean": self.mean.tolist(), "var": self.var.tolist(), "epsilon": self.epsilon, "clip": self.clip}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str, dim: int) -> Normalization:
        mean = np.asarray(_float_list(_require(data, "mean", where), f"{where}.mean", dim), dtype=np.float64)
        var = np.asarray(_float_list(_require(data, "var", where), f"{where}.var", dim), dtype=np.float64)
        if np.any(var < 0) or not np.all(np.isfinite(var)) or not np.all(np.isfinite(mean)):
            raise ManifestError(f"{where}: mean/var must be finite and var non-negative")
        eps = _positive_number(_require(data, "epsilon", where), f"{where}.epsilon")
        clip = _positive_number(_require(data, "clip", where), f"{where}.clip")
        return cls(mean=mean, var=var, epsilon=eps, clip=clip)


@dataclass(frozen=True)
class PolicyEntry:
    """One exported policy: its ONNX file and how its input and output map to the robot.

    :param name: agent name (``"left"``) or ``"team"`` for a centralized policy.
    :param onnx: ONNX file name, relative to the export folder.
    :param observation_fields: input segments, in order; their sizes sum to the input size.
    :param action_fields: output segments, in order; their sizes sum to the output size.
    :param action_low: lower action bound (the ONNX output is already in these units).
    :param action_high: upper action bound.
    :param layout: the AEN observation layout (own/partners/shared index ranges), or ``None``.
    :param actor_view: what an AEN agent's actor reads (``"own"`` or ``"local"``, :data:`ACTOR_VIEWS`), or
        ``None`` (a centralized policy; exports made before it was recorded).
    :param normalization: observation normalisation applied before the ONNX graph, or ``None``.
    :param source: where the policy came from (file, sha256, algorithm).
    :param onnx_sha256: SHA-256 of the ONNX file (64 hex digits), required and checked on load.
    """

    name: str
    onnx: str
    observation_fields: tuple[Field, ...]
    action_fields: tuple[Field, ...]
    action_low: np.ndarray
    action_high: np.ndarray
    layout: dict[str, Any] | None = None
    normalization: Normalization | None = None
    source: dict[str, Any] = field(default_factory=dict)
    onnx_sha256: str = ""
    actor_view: str | None = None

    @property
    def obs_dim(self) -> int:
        return sum(f.size for f in self.observation_fields)

    @property
    def action_dim(self) -> int:
        return sum(f.size for f in self.action_fields)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "onnx": self.onnx,
            "onnx_sha256": self.onnx_sha256,
            "observation": {
                "fields": [f.to_dict() for f in self.observation_fields],
                "layout": self.layout,
                "actor_view": self.actor_view,
                "normalization": None if self.normalization is None else self.normalization.to_dict(),
            },
            "action": {
                "low": self.action_low.tolist(),
                "high": self.action_high.tolist(),
                "fields": [f.to_dict() for f in self.action_fields],
            },
            "source": dict(self.source),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str) -> PolicyEntry:
        name = _name(_require(data, "name", where), f"{where}.name")
        onnx = _require(data, "onnx", where)
        if not isinstance(onnx, str) or not onnx or Path(onnx).name != onnx:
            # A bare file name only: a manifest must not point the controller outside its folder.
            raise ManifestError(f"{where}.onnx: expected a file name inside the export folder, got {onnx!r}")
        if "onnx_sha256" not in data:
            # Required: without it nothing ties the graph to what was exported (and parity-checked).
            raise ManifestError(f"{where}: missing key 'onnx_sha256' (the SHA-256 of {onnx}, checked on load); "
                                "re-export the policy with `sb3-aen export`")
        sha = data["onnx_sha256"]
        if not (isinstance(sha, str) and re.fullmatch(r"[0-9a-fA-F]{64}", sha)):
            raise ManifestError(f"{where}.onnx_sha256: expected 64 hex digits (a SHA-256), got {sha!r}")
        obs = _mapping(_require(data, "observation", where), f"{where}.observation")
        act = _mapping(_require(data, "action", where), f"{where}.action")
        ofields = tuple(Field.from_dict(f, f"{where}.observation.fields[{i}]")
                        for i, f in enumerate(_list(_require(obs, "fields", f"{where}.observation"),
                                                    f"{where}.observation.fields")))
        afields = tuple(Field.from_dict(f, f"{where}.action.fields[{i}]")
                        for i, f in enumerate(_list(_require(act, "fields", f"{where}.action"),
                                                    f"{where}.action.fields")))
        if not ofields or not afields:
            raise ManifestError(f"{where}: observation and action need at least one field each")
        adim = sum(f.size for f in afields)
        low = np.asarray(_float_list(_require(act, "low", f"{where}.action"), f"{where}.action.low", adim))
        high = np.asarray(_float_list(_require(act, "high", f"{where}.action"), f"{where}.action.high", adim))
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)):
            raise ManifestError(f"{where}.action: bounds must be finite with low < high")
        norm = obs.get("normalization")
        normalization = None
        if norm is not None:
            normalization = Normalization.from_dict(_mapping(norm, f"{where}.observation.normalization"),
                                                    f"{where}.observation.normalization", sum(f.size for f in ofields))
        layout = obs.get("layout")
        if layout is not None:
            layout = dict(_mapping(layout, f"{where}.observation.layout"))
        actor_view = obs.get("actor_view")
        if actor_view is not None and actor_view not in ACTOR_VIEWS:
            raise ManifestError(f"{where}.observation.actor_view: expected one of {ACTOR_VIEWS} or null, got {actor_view!r}")
        if actor_view is not None and layout is None:
            raise ManifestError(f"{where}.observation.actor_view: says what an AEN agent's actor reads, "
                                "but the policy has no layout")
        source = dict(_mapping(data.get("source", {}), f"{where}.source"))
        return cls(name=name, onnx=onnx, observation_fields=ofields, action_fields=afields,
                   action_low=low, action_high=high, layout=layout, normalization=normalization,
                   source=source, onnx_sha256=sha.lower(), actor_view=actor_view)


@dataclass(frozen=True)
class Manifest:
    """The whole export: policies, their shared rate, the arms they command, provenance.

    :param policies: one entry per exported policy (one per agent for a team, one for a centralized TD3).
    :param policy_rate_hz: the control frequency the policies were trained at (4 Hz in the paper).
    :param arms: arm name -> ``{"joints": [...]}``, the full joint list of each commanded arm.
    :param versions: library versions at export time.
    :param extra: free-form metadata (env id, delta the policy was fine-tuned for, ...).
    :param force_limit_n: the force limit (N) the controller enforces by default (optional; ``null`` or absent:
        none). ``sb3-aen export`` writes the one the team was trained or fine-tuned with; ``deploy
        --force-limit`` overrides it (:mod:`sb3_aen.deploy.force`).
    """

    policies: tuple[PolicyEntry, ...]
    policy_rate_hz: float
    arms: dict[str, dict[str, Any]] = field(default_factory=dict)
    versions: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    force_limit_n: float | None = None

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise :class:`ManifestError` naming the first inconsistency."""
        if not self.policies:
            raise ManifestError("manifest: no policies")
        _positive_number(self.policy_rate_hz, "manifest.policy_rate_hz")
        if self.force_limit_n is not None:
            _positive_number(self.force_limit_n, "manifest.force_limit_n")
        names = [p.name for p in self.policies]
        if len(set(names)) != len(names):
            raise ManifestError(f"manifest.policies: duplicate names {names}")
        self._validate_commands()

    def _validate_commands(self) -> None:
        commanded: dict[tuple[str, str], str] = {}
        for p in self.policies:
            for f in p.action_fields:
                if f.arm is None:
                    continue
                if f.arm not in self.arms:
                    raise ManifestError(f"policy '{p.name}': action field '{f.name}' commands unknown arm '{f.arm}'")
                joints = list(self.arms[f.arm].get("joints", ()))
                for j in f.joints:
                    if j not in joints:
                        raise ManifestError(f"policy '{p.name}': joint '{j}' is not a joint of arm '{f.arm}' {joints}")
                    if (f.arm, j) in commanded:
                        # Two policies summing velocities on one joint is never what a user meant.
                        raise ManifestError(
                            f"joint '{f.arm}.{j}' is commanded by both '{commanded[(f.arm, j)]}' and '{p.name}'")
                    commanded[(f.arm, j)] = p.name

    @property
    def is_team(self) -> bool:
        return len(self.policies) > 1

    def joint_limits(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Arm -> (q_min, q_max) for the arms whose entry declares limits (optional ``q_min``/``q_max``)."""
        return {arm: (np.asarray(spec["q_min"], dtype=np.float64), np.asarray(spec["q_max"], dtype=np.float64))
                for arm, spec in self.arms.items() if "q_min" in spec and "q_max" in spec}

    def to_dict(self) -> dict[str, Any]:
        out = {
            "format": FORMAT,
            "schema_version": SCHEMA_VERSION,
            "policy_rate_hz": float(self.policy_rate_hz),
            "arms": self.arms,
            "policies": [p.to_dict() for p in self.policies],
            "versions": self.versions,
            "extra": self.extra,
        }
        if self.force_limit_n is not None:  # optional: exports without one stay as they were
            out["force_limit_n"] = float(self.force_limit_n)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Manifest:
        fmt = _require(data, "format", "manifest")
        if fmt != FORMAT:
            raise ManifestError(f"manifest.format: expected '{FORMAT}', got {fmt!r}")
        version = _require(data, "schema_version", "manifest")
        if not isinstance(version, int) or isinstance(version, bool):
            raise ManifestError(f"manifest.schema_version: expected an integer, got {version!r}")
        if version != SCHEMA_VERSION:
            raise ManifestError(
                f"manifest.schema_version {version!r} is not supported by this controller (it reads {SCHEMA_VERSION}); "
                "re-export the policy with this version of sb3-aen")
        policies = _list(_require(data, "policies", "manifest"), "manifest.policies")
        arms = data.get("arms")
        arms = {} if arms is None else _mapping(arms, "manifest.arms")
        for arm, spec in arms.items():
            joints = _list(_require(_mapping(spec, f"manifest.arms.{arm}"), "joints", f"manifest.arms.{arm}"),
                           f"manifest.arms.{arm}.joints")
            for i, j in enumerate(joints):
                _name(j, f"manifest.arms.{arm}.joints[{i}]")
            if ("q_min" in spec) != ("q_max" in spec):
                raise ManifestError(f"manifest.arms.{arm}: give both q_min and q_max (joint limits, rad), or neither")
            if "q_min" in spec:
                lo = _float_list(spec["q_min"], f"manifest.arms.{arm}.q_min", len(joints))
                hi = _float_list(spec["q_max"], f"manifest.arms.{arm}.q_max", len(joints))
                if not all(a < b for a, b in zip(lo, hi)):
                    raise ManifestError(f"manifest.arms.{arm}: q_min must be below q_max for every joint")
        return cls(
            policies=tuple(PolicyEntry.from_dict(p, f"manifest.policies[{i}]") for i, p in enumerate(policies)),
            policy_rate_hz=_positive_number(_require(data, "policy_rate_hz", "manifest"), "manifest.policy_rate_hz"),
            arms={str(k): dict(v) for k, v in arms.items()},
            versions=dict(_mapping(data.get("versions", {}), "manifest.versions")),
            extra=dict(_mapping(data.get("extra", {}), "manifest.extra")),
            force_limit_n=(None if data.get("force_limit_n") is None
                           else _positive_number(data["force_limit_n"], "manifest.force_limit_n")),
        )

    def write(self, folder: str | Path) -> Path:
        """Write ``manifest.json`` into ``folder`` (the caller makes the folder appear atomically)."""
        path = Path(folder) / MANIFEST_NAME
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return path


def load_manifest(folder: str | Path, verify: bool = True) -> Manifest:
    """Read and validate ``folder/manifest.json``.

    :param folder: an export folder (or the manifest file itself).
    :param verify: check that every ONNX file exists and matches its recorded (required) SHA-256.
    :raises ManifestError: with a one-line message naming what is wrong.
    """
    path = Path(folder)
    if path.is_dir():
        path = path / MANIFEST_NAME
    if not path.is_file():
        raise ManifestError(f"{path}: no manifest (is this a folder written by `sb3-aen export`?)")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ManifestError(f"{path}: not valid JSON ({exc})") from None
    manifest = Manifest.from_dict(data)
    if verify:
        for p in manifest.policies:
            onnx_path = path.parent / p.onnx
            if not onnx_path.is_file():
                raise ManifestError(f"{onnx_path}: ONNX file of policy '{p.name}' is missing")
            check_onnx_sha256(onnx_path, p, sha256_file(onnx_path))
    return manifest


def check_onnx_sha256(onnx_path: str | Path, entry: PolicyEntry, digest: str) -> None:
    """Raise unless ``digest`` (of the bytes read from ``onnx_path``) is the entry's recorded SHA-256."""
    if not entry.onnx_sha256:
        raise ManifestError(f"policy '{entry.name}': no onnx_sha256 recorded for {Path(onnx_path).name}; "
                            "re-export the policy with `sb3-aen export`")
    if digest != entry.onnx_sha256.lower():
        raise ManifestError(f"{onnx_path}: SHA-256 does not match the manifest (file changed after export: "
                            "truncated or edited); copy the export folder again or re-export it")
