"""Run exported policies with onnxruntime: no torch, no SB3, no unpickling.

:class:`OnnxPolicy` is one ONNX actor: raw observation in, action in the env's units out (the affine
``[-1, 1] -> [low, high]`` rescale of SB3's ``unscale_action`` is part of the graph; observation
normalisation, if the manifest has one, is applied here in numpy before the graph).
:class:`TeamPolicy` runs every policy of an export folder on one robot state and concatenates their
outputs into one flat command vector whose order is described by a :class:`CommandLayout`.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from sb3_aen.deploy.manifest import Manifest, ManifestError, PolicyEntry, check_onnx_sha256, load_manifest

INPUT_NAME = "obs"
OUTPUT_NAME = "action"


class PolicyOutputError(ValueError):
    """A graph returned an output of another shape than its manifest entry's action (checked on every call)."""


def make_session(path: str | Path | bytes, threads: int = 1) -> ort.InferenceSession:
    """An onnxruntime CPU session (from a file or the model's bytes) tuned for one tiny MLP per tick.

    One thread and sequential execution: for a 2x256 MLP thread hand-offs cost more than the matmuls,
    and a controller must not compete with the robot driver for cores.
    """
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    model = path if isinstance(path, bytes) else str(path)
    return ort.InferenceSession(model, sess_options=opts, providers=["CPUExecutionProvider"])


def _shape(dims: Sequence[Any]) -> str:
    return "[" + ", ".join("?" if d is None else str(d) for d in dims) + "]"


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text[:300]}" if text else type(exc).__name__


def check_graph(session: ort.InferenceSession, entry: PolicyEntry, onnx_name: str) -> None:
    """Refuse a graph whose input/output names, types or shapes differ from what ``entry`` says.

    Checks the declared signature (one float input ``obs`` of shape ``[batch, obs_dim]``, one float
    output ``action`` of shape ``[batch, action_dim]``), then runs one zero observation through the graph
    and checks the output it really produces, since declared shapes may be symbolic or wrong.
    Without this, a graph with one output too many would shift every later command of a team onto the
    wrong joint (the team's concatenated command only has to match in total).

    :raises ManifestError: one line naming the policy, the graph's shape and the manifest's.
    """
    where = f"policy '{entry.name}': {onnx_name}"
    inputs, outputs = session.get_inputs(), session.get_outputs()
    if [i.name for i in inputs] != [INPUT_NAME] or [o.name for o in outputs] != [OUTPUT_NAME]:
        raise ManifestError(
            f"{where} has inputs {[i.name for i in inputs]} and outputs {[o.name for o in outputs]}; "
            f"expected one input '{INPUT_NAME}' and one output '{OUTPUT_NAME}' (re-export with `sb3-aen export`)")
    for arg, role, dim, fields in ((inputs[0], "input", entry.obs_dim, "observation"),
                                   (outputs[0], "output", entry.action_dim, "action")):
        if arg.type != "tensor(float)":
            raise ManifestError(f"{where} {role} '{arg.name}' is {arg.type}, expected tensor(float)")
        dims = list(arg.shape)
        if len(dims) != 2 or (isinstance(dims[1], int) and dims[1] != dim):
            raise ManifestError(
                f"{where} {role} '{arg.name}' has shape {_shape(dims)}, but the manifest's {fields} fields "
                f"sum to {dim} (expected [batch, {dim}]); the manifest and the graph are from different exports")
    try:
        (probe,) = session.run([OUTPUT_NAME], {INPUT_NAME: np.zeros((1, entry.obs_dim), dtype=np.float32)})
    except Exception as exc:  # onnxruntime's errors derive from Exception only
        raise ManifestError(f"{where} fails on a (1, {entry.obs_dim}) observation ({_one_line(exc)})") from None
    if np.shape(probe) != (1, entry.action_dim) or np.asarray(probe).dtype != np.float32:
        raise ManifestError(
            f"{where} output '{OUTPUT_NAME}' is {np.asarray(probe).dtype} of shape {_shape(np.shape(probe))} for one "
            f"observation, but the manifest's action fields sum to {entry.action_dim} "
            f"(expected float32 [1, {entry.action_dim}])")


class OnnxPolicy:
    """One exported actor.

    Loading checks, each failing with a one-line :class:`ManifestError`: the file's bytes match the
    entry's SHA-256 (the bytes checked are the bytes loaded), onnxruntime can parse the graph, and the
    graph's input and output shapes match the entry's observation and action sizes (:func:`check_graph`).

    :param onnx_path: the ONNX file.
    :param entry: its manifest entry (bounds, fields, normalisation).
    :param threads: onnxruntime intra-op threads.
    """

    def __init__(self, onnx_path: str | Path, entry: PolicyEntry, threads: int = 1) -> None:
        self.entry = entry
        onnx_path = Path(onnx_path)
        try:
            model = onnx_path.read_bytes()
        except OSError as exc:
            raise ManifestError(f"{onnx_path}: cannot read the ONNX file of policy '{entry.name}' ({exc})") from None
        check_onnx_sha256(onnx_path, entry, hashlib.sha256(model).hexdigest())
        try:
            self.session = make_session(model, threads)
        except Exception as exc:  # onnxruntime's errors (InvalidProtobuf, Fail, ...) derive from Exception only
            raise ManifestError(
                f"{onnx_path}: policy '{entry.name}': not a loadable ONNX graph ({_one_line(exc)}); "
                "the file is truncated or damaged, re-export it with `sb3-aen export`") from None
        check_graph(self.session, entry, onnx_path.name)
        self.low = entry.action_low.astype(np.float32)
        self.high = entry.action_high.astype(np.float32)
        self._buf = np.zeros((1, entry.obs_dim), dtype=np.float32)

    @classmethod
    def from_folder(cls, folder: str | Path, name: str | None = None, threads: int = 1) -> OnnxPolicy:
        """Load one policy of an export folder (the only one, or the one called ``name``)."""
        manifest = load_manifest(folder)
        entries = {p.name: p for p in manifest.policies}
        if name is None:
            if len(entries) != 1:
                raise ManifestError(f"{folder}: holds policies {sorted(entries)}; say which one")
            name = next(iter(entries))
        if name not in entries:
            raise ManifestError(f"{folder}: no policy '{name}' (has {sorted(entries)})")
        return cls(Path(folder) / entries[name].onnx, entries[name], threads)

    @property
    def obs_dim(self) -> int:
        return self.entry.obs_dim

    @property
    def action_dim(self) -> int:
        return self.entry.action_dim

    def predict(self, obs: np.ndarray) -> np.ndarray:
        """Actions for a batch ``(n, obs_dim)`` or a single observation ``(obs_dim,)``.

        The output is what ``model.predict(obs, deterministic=True)`` returns for the source model.
        """
        x = np.asarray(obs, dtype=np.float32)
        single = x.ndim == 1
        if single:
            x = x[None]
        if x.ndim != 2 or x.shape[1] != self.obs_dim:
            raise ValueError(
                f"policy '{self.entry.name}' takes observations of size {self.obs_dim}, got shape {np.shape(obs)}")
        if self.entry.normalization is not None:
            x = self.entry.normalization.apply(x)
        (a,) = self.session.run([OUTPUT_NAME], {INPUT_NAME: x})
        if np.shape(a) != (x.shape[0], self.action_dim):
            raise self._bad_output(a, x.shape[0])
        return a[0] if single else a

    def _bad_output(self, a: Any, batch: int) -> PolicyOutputError:
        return PolicyOutputError(
            f"policy '{self.entry.name}' returned an output of shape {_shape(np.shape(a))} for {batch} observation(s); "
            f"its manifest says [{batch}, {self.action_dim}] (a graph whose output width depends on its input)")

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if obs.shape == (self.obs_dim,):
            # Hot path of the control loop: reuse one input buffer, skip the batch bookkeeping.
            x = self._buf
            x[0] = obs
            if self.entry.normalization is not None:
                x = self.entry.normalization.apply(x)
            a = self.session.run([OUTPUT_NAME], {INPUT_NAME: x})[0]
            # checked on every call, not only at load: the load-time probe sees one (zero) observation, and a graph
            # whose width depends on its input would shift a team's commands onto the partner's joints
            if a.shape != (1, self.action_dim):
                raise self._bad_output(a, 1)
            return a[0]
        return self.predict(obs)


@dataclass(frozen=True)
class CommandLayout:
    """Where each entry of a flat command vector goes: ``slots[k] = (arm, joint_index)``.

    :param arms: arm name -> its full joint-name list (the backend sends one velocity per joint).
    :param slots: one ``(arm, joint index)`` per command entry, in command order.
    """

    arms: Mapping[str, Sequence[str]]
    slots: tuple[tuple[str, int], ...]

    @property
    def size(self) -> int:
        return len(self.slots)

    @classmethod
    def from_manifest(cls, manifest: Manifest) -> CommandLayout:
        arms = {a: tuple(spec.get("joints", ())) for a, spec in manifest.arms.items()}
        slots: list[tuple[str, int]] = []
        for p in manifest.policies:
            for f in p.action_fields:
                if f.arm is None or not f.joints:
                    raise ManifestError(
                        f"policy '{p.name}': action field '{f.name}' names no arm/joints, so it cannot drive a robot "
                        "(export with arm fields, e.g. `sb3-aen export` of a two-arm-lift run)")
                slots.extend((f.arm, arms[f.arm].index(j)) for j in f.joints)
        return cls(arms=arms, slots=tuple(slots))

    def slot_names(self) -> list[str]:
        return [f"{arm}.{self.arms[arm][j]}" for arm, j in self.slots]

    def to_arm_velocities(self, command: np.ndarray) -> dict[str, np.ndarray]:
        """Full per-arm joint-velocity vectors; joints no policy commands get zero (held)."""
        out = {arm: np.zeros(len(joints)) for arm, joints in self.arms.items()}
        for (arm, j), v in zip(self.slots, command):
            out[arm][j] = v
        return out

    def gather(self, q: Mapping[str, np.ndarray]) -> np.ndarray:
        """The measured positions of the commanded joints, in command order."""
        return np.array([q[arm][j] for arm, j in self.slots], dtype=np.float64)


def observation_from_state(entry: PolicyEntry, signals: Mapping[str, Any]) -> np.ndarray:
    """Concatenate the state signals named by ``entry``'s observation fields, checking their sizes."""
    parts = []
    for f in entry.observation_fields:
        if f.name not in signals:
            raise KeyError(f"policy '{entry.name}' needs signal '{f.name}', the robot state has {sorted(signals)}")
        v = np.atleast_1d(np.asarray(signals[f.name], dtype=np.float32))
        if v.shape != (f.size,):
            raise ValueError(f"signal '{f.name}' has shape {v.shape}, policy '{entry.name}' expects ({f.size},)")
        parts.append(v)
    return np.concatenate(parts)


class TeamPolicy:
    """All policies of an export folder, acting together on one robot state.

    Each policy sees only the signals its manifest names (an AEN-TD3 agent its own and its partner's
    joint angles; it never sees the partner's action), and the outputs are concatenated into one flat
    command in :attr:`layout` order, clipped to the manifest's action bounds (``low``/``high``): whatever a
    graph returns, no command leaves the bounds the policy was trained in.

    :param folder: export folder written by :func:`sb3_aen.export.export_policy` or ``export_team``.
    :param threads: onnxruntime threads per policy.
    """

    def __init__(self, folder: str | os.PathLike, threads: int = 1) -> None:
        self.folder = Path(folder)
        self.manifest = load_manifest(self.folder)
        self.layout = CommandLayout.from_manifest(self.manifest)
        self.policies = [OnnxPolicy(self.folder / p.onnx, p, threads) for p in self.manifest.policies]
        self.policy_rate_hz = self.manifest.policy_rate_hz
        # the manifest's float64 bounds (the policies' are float32: 0.001 would become 0.0010000000475)
        self.low = np.concatenate([np.asarray(p.entry.action_low, dtype=np.float64) for p in self.policies])
        self.high = np.concatenate([np.asarray(p.entry.action_high, dtype=np.float64) for p in self.policies])

    @property
    def size(self) -> int:
        return self.layout.size

    def __call__(self, signals: Mapping[str, Any]) -> np.ndarray:
        """One flat command (rad/s per commanded joint) for the given state signals."""
        action = np.concatenate([p(observation_from_state(p.entry, signals)) for p in self.policies]).astype(np.float64)
        # NaN stays NaN through clip: the loop stops on a non-finite output rather than send a bound
        return np.clip(action, self.low, self.high)

    @property
    def max_abs_action(self) -> float:
        """The largest action magnitude the manifest allows on any joint (rad/s)."""
        return float(np.max(np.maximum(np.abs(self.low), np.abs(self.high))))
