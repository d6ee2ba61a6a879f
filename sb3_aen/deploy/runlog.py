"""Per-tick record of a controller run: commanded and measured joints, pot height, refusals; CSV and plot.

matplotlib is imported inside :func:`plot_runs` only, so the controller does not need it.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

EXTRAS = ("pot_height", "tilt", "gripper_dist_dev")


class RunLog:
    """Rows of one run, one per control tick, plus events (safe stops).

    :param slots: names of the commanded joints (``"left.shoulder_lift"``...), in command order.
    """

    def __init__(self, slots: Sequence[str]) -> None:
        self.slots = list(slots)
        self.rows: list[dict[str, Any]] = []
        self.events: list[dict[str, Any]] = []

    def record(
        self,
        t: float,
        tick: int,
        command: np.ndarray,
        proposal: np.ndarray,
        q: np.ndarray,
        extras: Mapping[str, float],
        refused: bool,
        reason: str,
        new_action: np.ndarray | None,
        force: Mapping[str, float] | None = None,
    ) -> None:
        row: dict[str, Any] = {"t": t, "tick": tick, "refused": int(bool(refused)), "reason": reason,
                               "policy_step": int(new_action is not None)}
        for name, c, p, qq in zip(self.slots, command, proposal, q):
            row[f"cmd.{name}"] = float(c)
            row[f"proposed.{name}"] = float(p)
            row[f"q.{name}"] = float(qq)
        for key in EXTRAS:
            row[key] = float(extras.get(key, math.nan))
        for arm, value in (force or {}).items():
            row[f"force.{arm}"] = float(value)  # N, what the force watchdog judged
        self.rows.append(row)

    def event(self, t: float, tick: int, kind: str, detail: str) -> None:
        self.events.append({"t": t, "tick": tick, "kind": kind, "detail": detail})

    def column(self, name: str) -> np.ndarray:
        return np.array([r[name] for r in self.rows], dtype=np.float64)

    def commands(self) -> np.ndarray:
        """``(ticks, joints)`` array of the commands sent."""
        if not self.rows:
            return np.zeros((0, len(self.slots)))
        return np.array([[r[f"cmd.{s}"] for s in self.slots] for r in self.rows], dtype=np.float64)

    def smoothness(self) -> dict[str, float]:
        """Largest and RMS command change per tick (rad/s), over all joints: lower is smoother."""
        c = self.commands()
        if len(c) < 2:
            return {"max_step": 0.0, "rms_step": 0.0}
        d = np.diff(np.vstack([np.zeros((1, c.shape[1])), c]), axis=0)  # the first step starts from rest
        return {"max_step": float(np.abs(d).max()), "rms_step": float(np.sqrt(np.mean(d**2)))}

    def write_csv(self, path: str | Path) -> Path:
        """Write the rows (and, if any, a ``<name>.events.csv`` next to it)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fields = list(self.rows[0]) if self.rows else ["t", "tick"]
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields)
            w.writeheader()
            w.writerows(self.rows)
        if self.events:
            with open(path.with_suffix(".events.csv"), "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=["t", "tick", "kind", "detail"])
                w.writeheader()
                w.writerows(self.events)
        return path


def read_csv(path: str | Path) -> list[dict[str, str]]:
    """The rows of a run-log CSV as dicts of strings."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def plot_runs(runs: Mapping[str, RunLog], path: str | Path, title: str = "",
              window: tuple[float, float] | None = None) -> Path:
    """One figure: commanded velocity of each joint, pot height, and command change per tick, per run.

    :param runs: label -> run log (e.g. ``{"20 Hz interpolated": a, "4 Hz hold": b}``).
    :param path: PNG to write.
    :param title: figure title.
    :param window: ``(t_start, t_end)`` in seconds to zoom on (the 5-tick ramps are invisible over 50 s).
    """
    import matplotlib  # heavy: matplotlib, only when a plot is drawn (the controller needs numpy + onnxruntime)

    matplotlib.use("Agg")  # headless: the controller host usually has no display
    import matplotlib.pyplot as plt  # heavy: see above

    any_run = next(iter(runs.values()))
    n = len(any_run.slots)
    fig, axes = plt.subplots(n + 2, 1, figsize=(9, 1.7 * (n + 2)), sharex=True)
    for label, run in runs.items():
        t = run.column("t") if run.rows else np.zeros(0)
        c = run.commands()
        for j in range(n):
            axes[j].step(t, c[:, j], where="post", label=label, lw=1)
            axes[j].set_ylabel(run.slots[j].replace(".", "\n"), fontsize=7)
        axes[n].plot(t, run.column("pot_height") if run.rows else t, label=label)
        steps = np.abs(np.diff(np.vstack([np.zeros((1, n)), c]), axis=0)).max(axis=1) if len(c) else t
        axes[n + 1].plot(t, steps, label=label, lw=1)
    axes[n].set_ylabel("pot height (m)", fontsize=7)
    axes[n].axhline(1.3, color="k", ls=":", lw=0.8)
    axes[n + 1].set_ylabel("max |du| per\ntick (rad/s)", fontsize=7)
    axes[n + 1].set_xlabel("time (s)")
    if window is not None:
        axes[0].set_xlim(*window)
    axes[0].legend(fontsize=7, loc="upper right")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
