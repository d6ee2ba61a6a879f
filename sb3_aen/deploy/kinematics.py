"""UR5e forward kinematics, the arms' calibration file, and the pot-state estimator for real arms.

Pure numpy: the real-robot backend uses it to give the policies the shared features they were trained
on (pot height, tilt, gripper-distance ``gap``), which a UR arm does not measure.

- :func:`ur5e_fk`: the flange pose in the arm's base frame from the six joint angles, with the
  standard UR5e Denavit-Hartenberg parameters (:data:`UR5E_DH`).
- :class:`Calibration` / :func:`load_calibration`: each arm's base pose in one common world frame
  (z up), its tool (grip point) offset from the flange, and the pot height at the grasp.
- :class:`PotEstimator`: with both grippers clamping the pot's handles, the pot moves with the two
  grip points. Height = mean height of the two grip points + a constant offset, calibrated once at
  the grasped start (``pot_height_at_grasp``; 0.870 m in the simulator, measured once on a robot).
  Tilt = the angle to the world's z axis of the pot's z axis, estimated from the grippers' rotation
  since the start (averaged over both arms) and kept perpendicular to the line through both grip
  points (a rigid pot's axis is perpendicular to its handle line); the pot is taken to be level at
  the grasp. The gripper distance is ``|p_left - p_right|``, ``gap = (d_t - d_0) / delta``.

Calibration file (JSON)::

    {
      "format": "sb3-aen-calibration", "version": 1,
      "pot_height_at_grasp": 0.870,
      "arms": {
        "left":  {"base": {"position": [0.0, -0.56, 0.912], "rpy": [0.0, 0.0, -1.5707963]},
                  "tool": [0.0, 0.0, 0.145]},
        "right": {"base": {"position": [0.0,  0.56, 0.912], "rpy": [0.0, 0.0,  1.5707963]},
                  "tool": [0.0, 0.0, 0.145]}
      }
    }

``base`` is the pose of the arm's base frame (the frame ``getActualTCPPose`` is reported in, the DH
base frame) in the common world frame: ``position`` in metres and ``rpy`` (roll, pitch, yaw in rad,
``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``), or ``{"matrix": 4x4}``. ``tool`` is the grip point in the
flange frame (m; default ``[0, 0, 0]``). The values above are the simulator's scene.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

CALIBRATION_FORMAT = "sb3-aen-calibration"

#: Standard UR5e DH parameters (Universal Robots): d (m), a (m), alpha (rad) per joint.
UR5E_DH = {
    "d": (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996),
    "a": (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0),
    "alpha": (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0),
}

#: UR5e joint-position limits (rad): +-2 pi on every joint except the elbow, +-pi (self-collision).
UR5E_Q_MIN = np.array([-2 * math.pi, -2 * math.pi, -math.pi, -2 * math.pi, -2 * math.pi, -2 * math.pi])
UR5E_Q_MAX = -UR5E_Q_MIN

#: The pot body's height at the grasped start in the simulator (m).
SIM_POT_HEIGHT_AT_GRASP = 0.870
#: The gripper-distance limit the two-arm lift trains with by default (m); ``gap`` is in units of it.
DEFAULT_GAP_DELTA = 0.02


class CalibrationError(ValueError):
    """A calibration file is missing, malformed or inconsistent; the message says where."""


def ur5e_fk(q: ArrayLike) -> np.ndarray:
    """4x4 pose of the UR5e flange (tool0) in the base frame for joint angles ``q`` (rad)."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (6,):
        raise ValueError(f"ur5e_fk needs 6 joint angles, got shape {q.shape}")
    T = np.eye(4)
    for qi, d, a, alpha in zip(q, UR5E_DH["d"], UR5E_DH["a"], UR5E_DH["alpha"]):
        ct, st, ca, sa = math.cos(qi), math.sin(qi), math.cos(alpha), math.sin(alpha)
        T = T @ np.array([[ct, -st * ca, st * sa, a * ct],
                          [st, ct * ca, -ct * sa, a * st],
                          [0.0, sa, ca, d],
                          [0.0, 0.0, 0.0, 1.0]])
    return T


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def pose_matrix(position: Sequence[float], rotation: np.ndarray | None = None) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = np.asarray(position, dtype=np.float64)
    if rotation is not None:
        T[:3, :3] = rotation
    return T


def _numbers(value: Any, where: str, size: int) -> list[float]:
    if not isinstance(value, list) or len(value) != size:
        raise CalibrationError(f"{where}: expected a list of {size} numbers, got {value!r}")
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise CalibrationError(f"{where}: expected finite numbers, got {value!r}")
    return [float(v) for v in value]


@dataclass(frozen=True)
class ArmCalibration:
    """One arm: its base pose in the world frame and the grip point in its flange frame."""

    base: np.ndarray  # 4x4, world <- base
    tool: np.ndarray = field(default_factory=lambda: np.zeros(3))  # grip point in the flange frame (m)

    def grip_pose(self, q: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation (3, 3) of the grip point for joint angles ``q``."""
        T = self.base @ ur5e_fk(q)
        return T[:3, :3] @ self.tool + T[:3, 3], T[:3, :3]

    @classmethod
    def from_dict(cls, data: Any, where: str) -> ArmCalibration:
        if not isinstance(data, Mapping) or "base" not in data:
            raise CalibrationError(f"{where}: expected an object with a 'base' pose")
        base = data["base"]
        if isinstance(base, Mapping) and "matrix" in base:
            rows = base["matrix"]
            if not isinstance(rows, list) or len(rows) != 4:
                raise CalibrationError(f"{where}.base.matrix: expected 4 rows of 4 numbers")
            T = np.array([_numbers(r, f"{where}.base.matrix[{i}]", 4) for i, r in enumerate(rows)])
            if not np.allclose(T[3], [0, 0, 0, 1]):
                raise CalibrationError(f"{where}.base.matrix: the last row must be [0, 0, 0, 1]")
        elif isinstance(base, Mapping) and "position" in base:
            rpy = _numbers(base.get("rpy", [0.0, 0.0, 0.0]), f"{where}.base.rpy", 3)
            T = pose_matrix(_numbers(base["position"], f"{where}.base.position", 3), rpy_matrix(*rpy))
        else:
            raise CalibrationError(f"{where}.base: expected {{'position': [x, y, z], 'rpy': [r, p, y]}} "
                                   "or {'matrix': 4x4}")
        R = T[:3, :3]
        if not (np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0):
            raise CalibrationError(f"{where}.base: the rotation is not a proper rotation matrix")
        tool = np.asarray(_numbers(data.get("tool", [0.0, 0.0, 0.0]), f"{where}.tool", 3))
        return cls(base=T, tool=tool)


@dataclass(frozen=True)
class Calibration:
    """Both arms' base poses (one common world frame) and the pot height at the grasp."""

    arms: dict[str, ArmCalibration]
    pot_height_at_grasp: float = SIM_POT_HEIGHT_AT_GRASP

    @classmethod
    def from_dict(cls, data: Any, where: str = "calibration") -> Calibration:
        if not isinstance(data, Mapping):
            raise CalibrationError(f"{where}: expected a JSON object")
        if data.get("format", CALIBRATION_FORMAT) != CALIBRATION_FORMAT:
            raise CalibrationError(f"{where}.format: expected '{CALIBRATION_FORMAT}', got {data.get('format')!r}")
        arms = data.get("arms")
        if not isinstance(arms, Mapping) or not arms:
            raise CalibrationError(f"{where}: missing 'arms' (arm name -> {{'base': ..., 'tool': ...}})")
        h = data.get("pot_height_at_grasp", SIM_POT_HEIGHT_AT_GRASP)
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not math.isfinite(h):
            raise CalibrationError(f"{where}.pot_height_at_grasp: expected a finite number (m), got {h!r}")
        return cls(arms={str(a): ArmCalibration.from_dict(v, f"{where}.arms.{a}") for a, v in arms.items()},
                   pot_height_at_grasp=float(h))


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration JSON file (format in the module docstring); one-line :class:`CalibrationError`."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read the calibration file ({exc.strerror or exc})") from None
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{path}: not valid JSON ({exc})") from None
    try:
        return Calibration.from_dict(data, where=str(path))
    except CalibrationError:
        raise
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{path}: {exc}") from None


class PotEstimator:
    """Pot height, tilt and gripper distance from both arms' measured joint angles (see module docstring).

    The first :meth:`estimate` call is the grasped start: it fixes ``d_0``, the grippers' start rotations
    and the height offset ``pot_height_at_grasp - mean grip-point height``. Call :meth:`reset` before a
    new grasp.

    :param calibration: both arms' base poses and tool offsets.
    :param arms: the two arms, in order (``("left", "right")``).
    :param gap_delta: the delta ``gap`` is measured in (the one the policy was trained with).
    """

    def __init__(self, calibration: Calibration, arms: Sequence[str] = ("left", "right"),
                 gap_delta: float = DEFAULT_GAP_DELTA) -> None:
        self.arms = tuple(arms)
        if len(self.arms) != 2:
            raise CalibrationError(f"the pot estimator needs exactly two arms, got {list(self.arms)}")
        missing = [a for a in self.arms if a not in calibration.arms]
        if missing:
            raise CalibrationError(f"the calibration has no base pose for arm(s) {missing} "
                                   f"(it has {sorted(calibration.arms)})")
        if not (math.isfinite(gap_delta) and gap_delta > 0):
            raise ValueError(f"gap_delta must be positive, got {gap_delta!r}")
        self.calibration = calibration
        self.gap_delta = float(gap_delta)
        self.reset()

    def reset(self) -> None:
        self._start: dict[str, Any] | None = None

    def grip_points(self, q: Mapping[str, np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
        return [self.calibration.arms[a].grip_pose(q[a]) for a in self.arms]

    def estimate(self, q: Mapping[str, np.ndarray]) -> dict[str, float]:
        """``pot_height`` (m), ``tilt`` (rad), ``gripper_distance`` (m), ``gripper_dist_dev`` (m), ``gap``."""
        (p0, R0), (p1, R1) = self.grip_points(q)
        d = float(np.linalg.norm(p1 - p0))
        z_mid = 0.5 * float(p0[2] + p1[2])
        if self._start is None:
            self._start = {"d0": d, "R": (R0, R1),
                           "offset": self.calibration.pot_height_at_grasp - z_mid}
        s = self._start
        # The pot's z axis, level at the grasp, turns with each gripper: z_i = R_i(t) R_i(0)^T e_z.
        z = R0 @ s["R"][0][2] + R1 @ s["R"][1][2]
        u = (p1 - p0) / d if d > 0 else np.zeros(3)
        z = z - float(z @ u) * u  # a rigid pot's axis stays perpendicular to its handle line
        n = float(np.linalg.norm(z))
        tilt = math.acos(max(-1.0, min(1.0, z[2] / n))) if n > 0 else math.nan
        return {"pot_height": z_mid + s["offset"], "tilt": tilt, "gripper_distance": d,
                "gripper_dist_dev": abs(d - s["d0"]), "gap": (d - s["d0"]) / self.gap_delta}


def shared_vector(estimate: Mapping[str, float], names: Sequence[str]) -> np.ndarray:
    """The ``shared`` observation in the two-arm lift's feature order (``height``, ``tilt``, ``gap``)."""
    key = {"height": "pot_height", "tilt": "tilt", "gap": "gap"}
    return np.array([estimate[key[n]] for n in names], dtype=np.float64)
