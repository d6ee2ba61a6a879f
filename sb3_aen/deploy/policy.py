"""Run exported policies with onnxruntime: no torch, no SB3, no unpickling.

:class:`OnnxPolicy` is one ONNX actor: raw observation in, action in the env's units out (the affine
``[-1, 1] -> [low, high]`` rescale of SB3's ``unscale_action`` is part of the graph; observation
normalisation, if the manifest has one, is applied here in numpy before the graph).
:class:`TeamPolicy` runs every policy of an export folder on one robot state and concatenates their
outputs into one flat command vector whose order is described by a :class:`CommandLayout`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from sb3_aen.deploy.manifest import Manifest, ManifestError, PolicyEntry, load_manifest

INPUT_NAME = "obs"
OUTPUT_NAME = "action"


def make_session(path: str | Path, threads: int = 1) -> ort.InferenceSession:
    """An onnxruntime CPU session tuned for one tiny MLP per tick.

    One thread and sequential execution: for a 2x256 MLP thread hand-offs cost more than the matmuls,
    and a controller must not compete with the robot driver for cores.
    """
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])


class OnnxPolicy:
    """One exported actor.

    :param onnx_path: the ONNX file.
    :param entry: its manifest entry (bounds, fields, normalisation).
    :param threads: onnxruntime intra-op threads.
    """

    def __init__(self, onnx_path: str | Path, entry: PolicyEntry, threads: int = 1) -> None:
        self.entry = entry
        self.session = make_session(onnx_path, threads)
        inputs = self.session.get_inputs()
        if len(inputs) != 1 or inputs[0].name != INPUT_NAME:
            raise ManifestError(f"{onnx_path}: expected one input named '{INPUT_NAME}', got {[i.name for i in inputs]}")
        width = inputs[0].shape[-1]
        if isinstance(width, int) and width != entry.obs_dim:
            raise ManifestError(
                f"{onnx_path}: graph takes {width} inputs but the manifest's observation fields sum to {entry.obs_dim}")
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
        return a[0] if single else a

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if obs.shape == (self.obs_dim,):
            # Hot path of the control loop: reuse one input buffer, skip the batch bookkeeping.
            x = self._buf
            x[0] = obs
            if self.entry.normalization is not None:
                x = self.entry.normalization.apply(x)
            return self.session.run([OUTPUT_NAME], {INPUT_NAME: x})[0][0]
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
    command in :attr:`layout` order.

    :param folder: export folder written by :func:`sb3_aen.export.export_policy` or ``export_team``.
    :param threads: onnxruntime threads per policy.
    """

    def __init__(self, folder: str | Path, threads: int = 1) -> None:
        self.folder = Path(folder)
        self.manifest = load_manifest(self.folder)
        self.layout = CommandLayout.from_manifest(self.manifest)
        self.policies = [OnnxPolicy(self.folder / p.onnx, p, threads) for p in self.manifest.policies]
        self.policy_rate_hz = self.manifest.policy_rate_hz
        self.low = np.concatenate([p.low for p in self.policies]).astype(np.float64)
        self.high = np.concatenate([p.high for p in self.policies]).astype(np.float64)

    @property
    def size(self) -> int:
        return self.layout.size

    def __call__(self, signals: Mapping[str, Any]) -> np.ndarray:
        """One flat command (rad/s per commanded joint) for the given state signals."""
        return np.concatenate([p(observation_from_state(p.entry, signals)) for p in self.policies]).astype(np.float64)
