"""The force watchdog: stop the arms when a gripper pushes or pulls on the part harder than a limit.

The gripper-distance margin (``gripper_delta``) bounds pulling but not squeezing: the rigid pot resists
compression far more than extension, so 1 cm of squeeze already costs 30-43 N (docs/results/handle_force.md).
A force limit bounds both. Three places enforce it: the training env (``force_limit=``), fine-tuning
(``finetune --force-limit``) and, here, the controller.

What "the force" is, per backend (one magnitude per arm, newtons):

- **simulator** (:class:`~sb3_aen.deploy.robots.SimBackend`): the net contact force of the arm's gripper on
  its pot handle (``sb3_aen.envs.two_arm_lift.forces``), exactly what the training env's ``force_limit``
  checks. It includes the arm's share of the pot's weight (a grasp held still reads up to 16.6 N).
- **UR** (:class:`~sb3_aen.deploy.robots.URBackend` with force sensing): ``getActualTCPForce()``, the flange
  sensor's force at the TCP in the base frame (the controller already subtracts the payload set on the
  pendant), minus a rest reading taken at the grasped start before the first command (:class:`RestForce`).
  So on a robot the watchdog sees the force *beyond holding still*: the pot's weight share, the gripper's
  residual weight and the sensor's bias are compensated, which the simulator's figure does not do. Set the
  robot's limit from the simulator's table minus the rest force (docs/deployment.md).

The watchdog (:class:`ForceWatchdog`) stops on the first tick that a reading exceeds the limit, is not a finite
number (a string is no number), is negative (a magnitude never is), is missing for an arm the cell has (the arms
are given up front, not learnt from the first reading), or has not been refreshed for ``max_age_s`` (a frozen
sensor reports a plausible, constant number: the one failure a threshold alone cannot see). A reading is fresh when
its stamp rises above every earlier one; what the stamp means is the backend's to say: on a UR it is the arm's
clock at the last tick the sensor's six values changed (``URBackend``), since ``getTimestamp`` keeps moving while
``getActualTCPForce`` is frozen, and a real flange sensor is noisy, so six values repeated exactly are no new
measurement.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

#: Why the watchdog stopped; the loop reports ``safety_<reason>: <detail>``.
FORCE_STOP_REASONS = ("force_limit", "force_nonfinite", "force_invalid", "force_missing", "force_stale")
#: A reading older than this (s) is stale, as the loop's joint readings are (``LoopConfig.max_state_age_s``).
DEFAULT_MAX_FORCE_AGE_S = 0.15


class ForceCalibrationError(RuntimeError):
    """The rest force could not be taken (an arm moved, or its sensor gave no usable reading)."""


def validate_force_limit_n(value: Any, where: str = "force_limit_n") -> float | None:
    """``value`` as a force limit in newtons (a finite number > 0), or ``None`` (no limit)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{where} must be a number of newtons > 0 or null, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{where} must be a finite number of newtons > 0 or null, got {value!r}")
    return value


class ForceWatchdog:
    """Per-arm check of measured forces against a limit; one :meth:`check` per control tick.

    :param limit_n: the limit (N).
    :param dt: the control period (s): the age of a reading is counted in ticks of it.
    :param max_age_s: a reading whose timestamp has not risen above every earlier one for longer than this is
        stale.
    :param arms: the arms that must report a force on every tick (the cell's: the control loop passes its
        backend's, :meth:`require`). ``None``: the arms of the first reading, for the watchdog used alone.
    """

    def __init__(self, limit_n: float, dt: float, max_age_s: float = DEFAULT_MAX_FORCE_AGE_S,
                 arms: Sequence[str] | None = None) -> None:
        self.limit_n = cast(float, validate_force_limit_n(limit_n, "force limit"))  # None only for a None limit_n
        if not (math.isfinite(max_age_s) and max_age_s > 0):
            raise ValueError(f"max_force_age_s must be a positive number of seconds, got {max_age_s!r}")
        self.dt, self.max_age_s = float(dt), float(max_age_s)
        self.arms: tuple[str, ...] | None = None if arms is None else tuple(arms)
        self.peak_n: dict[str, float] = {}
        self.reset()

    def require(self, arms: Sequence[str]) -> None:
        """Every one of ``arms`` must report a force on every tick, from the first."""
        self.arms = tuple(arms)
        self.reset()

    def reset(self) -> None:
        """Forget the readings' history (after a stop, a new run); the peaks are kept for the report."""
        self._arms: tuple[str, ...] | None = self.arms
        self._stamps: dict[str, float] = {}
        self._unchanged: dict[str, int] = {}

    def check(self, force: Mapping[str, float] | None, stamps: Mapping[str, float] | None = None) -> tuple[str, str]:
        """``(reason, detail)`` to stop now, or ``("", "")``.

        :param force: arm -> force magnitude (N) measured this tick.
        :param stamps: arm -> when that reading was measured, on the arm's own clock (s); without them the
            readings' age is not checked here (the loop still checks the joint readings').
        """
        if not force:
            return "force_missing", "the robot reports no force reading (a force limit needs a backend that measures force)"
        if self._arms is None:
            self._arms = tuple(force)
        for arm in self._arms:
            if arm not in force:
                return "force_missing", f"no force reading from arm '{arm}'"
        for arm, value in force.items():
            verdict = self._check_arm(arm, value, None if stamps is None else stamps.get(arm))
            if verdict[0]:
                return verdict
        return "", ""

    def _check_arm(self, arm: str, value: Any, stamp: Any) -> tuple[str, str]:
        # a number only: a string or a bool from a broken driver is no reading (float("12") would pass)
        number = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
        f = float(value) if number else math.nan
        if not math.isfinite(f):
            return "force_nonfinite", f"arm '{arm}' reported a force of {value!r}"
        if f < 0:
            return "force_invalid", f"arm '{arm}' reported a force of {f:.1f} N: a magnitude is never negative"
        self.peak_n[arm] = max(self.peak_n.get(arm, 0.0), f)
        if stamp is not None:
            stale = self._age(arm, stamp)
            if stale:
                return "force_stale", f"arm '{arm}': {stale}"
        if f > self.limit_n:
            return "force_limit", f"arm '{arm}' measured {f:.1f} N, above the {self.limit_n:g} N limit"
        return "", ""

    def _age(self, arm: str, stamp: Any) -> str:
        try:
            t = float(stamp)
        except (TypeError, ValueError):
            t = math.nan
        if not math.isfinite(t):
            return f"the force reading's timestamp is not finite ({stamp!r})"
        newest = self._stamps.get(arm)
        if newest is None or t > newest:  # a stamp that alternates or runs backwards is no new reading
            self._stamps[arm], self._unchanged[arm] = t, 0
            return ""
        self._unchanged[arm] += 1
        age = self._unchanged[arm] * self.dt
        if age > self.max_age_s + 1e-12:
            return f"no new force reading for {age:.3f} s"
        return ""


@dataclass(frozen=True)
class RestForce:
    """What one arm's flange sensor reads at rest, holding the part: removed from every later reading.

    A reading (base frame) is modelled as ``weight + R(q) @ bias + external``: ``weight`` is constant in the
    base frame (gravity on whatever hangs below the sensor that the pendant's payload does not cover: the
    part's share, a payload set slightly wrong), ``bias`` turns with the tool (the sensor's own offset), and
    ``R(q)`` is the flange's orientation from forward kinematics. One rest pose cannot tell a vertical bias
    from weight, so the vertical part of the rest reading is taken as weight and the horizontal part as bias.
    :meth:`external` is then exactly zero at the calibration pose and stays close to it while the tool turns
    little (the lift tilts it by a few degrees).

    :param weight_base: (3,) N, base frame.
    :param bias_tool: (3,) N, flange frame.
    :param noise_n: spread of the rest samples (N), for the docs' "what to set" advice and the summary.
    """

    weight_base: np.ndarray
    bias_tool: np.ndarray
    noise_n: float

    @classmethod
    def from_samples(cls, forces_base: ArrayLike, rotation: np.ndarray) -> RestForce:
        """From ``forces_base`` ((n, 3) N, base frame) read at rest at the flange orientation ``rotation``."""
        f = np.asarray(forces_base, dtype=np.float64)
        if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or not np.all(np.isfinite(f)):
            raise ValueError(f"rest force samples must be a non-empty (n, 3) array of finite newtons, got shape {f.shape}")
        mean = f.mean(axis=0)
        weight = np.array([0.0, 0.0, mean[2]])
        bias = np.asarray(rotation, dtype=np.float64).T @ (mean - weight)
        return cls(weight_base=weight, bias_tool=bias, noise_n=float(np.linalg.norm(f.std(axis=0))))

    def external(self, force_base: ArrayLike, rotation: np.ndarray) -> np.ndarray:
        """The reading ``force_base`` (3,) minus what the arm reads at rest at orientation ``rotation``."""
        return np.asarray(force_base, dtype=np.float64) - self.weight_base - np.asarray(rotation) @ self.bias_tool

    def to_dict(self) -> dict[str, Any]:
        return {"weight_base_n": self.weight_base.tolist(), "bias_tool_n": self.bias_tool.tolist(),
                "noise_n": self.noise_n}
