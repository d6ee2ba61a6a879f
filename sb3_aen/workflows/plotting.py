"""Figures from run folders (matplotlib, Agg backend: no display needed).

- :func:`plot_learning_curves`: episode return during training, mean and spread (min-max band, and +-1 std)
  over the seeds of each algorithm, against episodes (the paper's Figures 5 and 6) or timesteps;
  :func:`plot_seed_curves`: one algorithm's seeds one by one, with their mean.
- :func:`plot_eval_curves`: the noise-free evaluations during training (final pot height, success).
- :func:`plot_height_trajectories`: pot height over one noise-free episode per run (the paper's Figure 8).
- :func:`plot_runs`: all of them for a list of runs (``sb3-aen plot``).
"""

from __future__ import annotations

import os
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sb3_aen import registry
from sb3_aen.common.files import atomic_path
from sb3_aen.workflows.config import ALGOS
from sb3_aen.workflows.run_envs import make_parallel_env
from sb3_aen.workflows.io import check_not_root_or_source, read_csv
from sb3_aen.workflows.runs import EPISODES_CSV, EVALUATIONS_CSV, RunError, RunInfo, read_run


def _plt() -> Any:
    import matplotlib  # heavy: matplotlib, only when a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy: see above

    return plt


def _save(fig: Any, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return path


def run_label(run: RunInfo) -> str:
    label = ALGOS[run.algo]["label"]
    return f"{label} (delta {'-'.join(f'{d:g}' for d in run.manifest['deltas'])})" if run.manifest.get("deltas") else label


def group_runs(runs: Sequence[RunInfo]) -> dict[str, list[RunInfo]]:
    groups: dict[str, list[RunInfo]] = defaultdict(list)
    for run in runs:
        groups[run_label(run)].append(run)
    return dict(groups)


def _curve(run: RunInfo, x: str, metric: str) -> tuple[np.ndarray, np.ndarray]:
    rows = read_csv(run.path / EPISODES_CSV)
    xs = [float(r["episode"] if x == "episode" else r["timesteps"]) for r in rows if r.get(metric, "") != ""]
    ys = [float(r[metric]) for r in rows if r.get(metric, "") != ""]
    return np.asarray(xs), np.asarray(ys)


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or len(y) < 2:
        return y
    window = min(window, len(y))
    kernel = np.ones(window)
    num = np.convolve(y, kernel, mode="full")[: len(y)]
    den = np.convolve(np.ones_like(y), kernel, mode="full")[: len(y)]
    return num / den  # trailing moving average, defined from the first episode


def aggregate(
    curves: Sequence[tuple[np.ndarray, np.ndarray]], points: int = 200
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(grid, mean, std, lo, hi)`` of several curves interpolated on a common grid (up to the shortest run)."""
    curves = [(x, y) for x, y in curves if len(x) > 0]
    if not curves:
        raise ValueError("no data")
    end = min(x[-1] for x, _ in curves)
    start = max(x[0] for x, _ in curves)
    grid = np.linspace(start, end, points) if end > start else np.array([start])
    stack = np.stack([np.interp(grid, x, y) for x, y in curves])
    return grid, stack.mean(0), stack.std(0), stack.min(0), stack.max(0)


def plot_learning_curves(
    runs: Sequence[RunInfo],
    path: str | os.PathLike,
    x: str = "episode",
    metric: str = "return",
    smooth: int = 20,
    title: str | None = None,
) -> Path:
    """Mean (line), +-1 std (dark band) and min-max over seeds (light band) of ``metric`` per algorithm."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    drawn = 0
    for k, (label, group) in enumerate(group_runs(runs).items()):
        curves = []
        for run in group:
            xs, ys = _curve(run, x, metric)
            if len(xs):
                curves.append((xs, _smooth(ys, smooth)))
        if not curves:
            continue
        color = f"C{k}"
        grid, mean, std, lo, hi = aggregate(curves)
        if len(curves) == 1:
            ax.plot(curves[0][0], curves[0][1], color=color, label=f"{label} (1 seed)")
        else:
            ax.fill_between(grid, lo, hi, color=color, alpha=0.15, linewidth=0)
            ax.fill_between(grid, mean - std, mean + std, color=color, alpha=0.3, linewidth=0)
            ax.plot(grid, mean, color=color, label=f"{label} (mean of {len(curves)} seeds)")
        drawn += 1
    if not drawn:
        plt.close(fig)
        raise RunError(f"no {EPISODES_CSV} rows with {metric!r} in the given runs")
    ax.set_xlabel("episode" if x == "episode" else "timesteps")
    ax.set_ylabel(f"episode {metric}" + (f" (moving mean of {smooth})" if smooth > 1 else ""))
    ax.set_title(title or "Returns during training")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, Path(path))


def plot_seed_curves(
    runs: Sequence[RunInfo],
    path: str | os.PathLike,
    x: str = "episode",
    metric: str = "return",
    smooth: int = 20,
    title: str | None = None,
) -> Path:
    """One algorithm's seeds: a thin line per seed and their mean (the paper shows each trial, Figs 5-6)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    curves = []
    for k, run in enumerate(runs):
        xs, ys = _curve(run, x, metric)
        if len(xs):
            ys = _smooth(ys, smooth)
            curves.append((xs, ys))
            ax.plot(xs, ys, color=f"C{k % 10}", lw=0.8, alpha=0.7, label=f"seed {run.seed}")
    if not curves:
        plt.close(fig)
        raise RunError(f"no {EPISODES_CSV} rows with {metric!r} in the given runs")
    if len(curves) > 1:
        grid, mean, *_ = aggregate(curves)
        ax.plot(grid, mean, color="k", lw=2, label="mean")
    ax.set_xlabel("episode" if x == "episode" else "timesteps")
    ax.set_ylabel(f"episode {metric}" + (f" (moving mean of {smooth})" if smooth > 1 else ""))
    ax.set_title(title or f"Returns during {run_label(runs[0])} training")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return _save(fig, Path(path))


def plot_eval_curves(runs: Sequence[RunInfo], path: str | os.PathLike, metric: str = "final_height") -> Path | None:
    """Noise-free evaluations during training: ``metric`` against timesteps, mean and range per algorithm."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    drawn = 0
    for k, (label, group) in enumerate(group_runs(runs).items()):
        curves = []
        for run in group:
            rows = [r for r in read_csv(run.path / EVALUATIONS_CSV) if r.get(metric, "") != ""]
            if rows:
                curves.append((np.array([float(r["timesteps"]) for r in rows]), np.array([float(r[metric]) for r in rows])))
        if not curves:
            continue
        color = f"C{k}"
        if len(curves) == 1:
            ax.plot(*curves[0], "o-", color=color, ms=3, label=label)
        else:
            grid, mean, _, lo, hi = aggregate(curves, points=100)
            ax.fill_between(grid, lo, hi, color=color, alpha=0.2, linewidth=0)
            ax.plot(grid, mean, color=color, label=f"{label} (mean of {len(curves)} seeds)")
        drawn += 1
    if not drawn:
        plt.close(fig)
        return None
    ax.set_xlabel("timesteps")
    ax.set_ylabel({"final_height": "final height, noise-free (m)"}.get(metric, metric))
    ax.set_title("Noise-free evaluation during training")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, Path(path))


def plot_height_trajectories(
    trajectories: Mapping[str, Sequence[float | None]],
    path: str | os.PathLike,
    dt: float = 0.25,
    success_height: float | None = 1.3,
    title: str = "Component height, noise-free episode",
) -> Path:
    """Pot height over time, one line per run (Figure 8). ``trajectories``: ``{label: heights per step}``."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for k, (label, heights) in enumerate(trajectories.items()):
        h = np.array([np.nan if v is None else float(v) for v in heights])
        ax.plot(np.arange(len(h)) * dt, h, color=f"C{k}", label=label)
    if success_height is not None:
        ax.axhline(success_height, color="k", ls="--", lw=0.8, label=f"success height {success_height:g} m")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("height (m)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, Path(path))


def episode_heights(run: RunInfo, rollout: bool = True) -> list[float | None] | None:
    """Heights of the run's noise-free episode: from ``evaluation.json`` if present, else a fresh rollout."""
    from sb3_aen.workflows.evaluation import evaluate_run, read_evaluation  # heavy: torch/SB3 (loads checkpoints)

    ev = read_evaluation(run.path)
    if ev and ev.get("episode_records"):
        return ev["episode_records"][0].get("heights")
    if not rollout:
        return None
    return evaluate_run(run.path, episodes=1, out="")["episode_records"][0]["heights"]


def scripted_heights(backend: str = "mujoco", env_kwargs: Mapping[str, Any] | None = None) -> list[float | None]:
    """Pot heights of the scripted reference lift (a reference line in Figure 8)."""
    from sb3_aen.envs.two_arm_lift import ScriptedLift  # heavy: MuJoCo
    from sb3_aen.workflows.evaluation import rollout_team  # heavy: torch/SB3

    env = make_parallel_env("two_arm_lift", backend, dict(env_kwargs or {}))
    try:
        return rollout_team(ScriptedLift(env.model), env)["heights"]
    finally:
        env.close()


#: The figures :func:`plot_runs` writes (``learning_curves_<algo>.png`` too).
TENSORBOARD_FIGURE = "tensorboard_scalars.png"  # sb3_aen.workflows.tensorboard_plots: any TensorBoard log folder
PLOT_NAMES = ("learning_curves.png", "eval_curves.png", "height_trajectories.png", TENSORBOARD_FIGURE)
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _is_png(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(8) == _PNG_MAGIC
    except OSError:
        return False


def _figures_in(folder: Path) -> list[Path]:
    """The files in ``folder`` named as the figures :func:`plot_runs` writes."""
    return [p for p in folder.iterdir() if p.name in PLOT_NAMES or
            (p.name.startswith("learning_curves_") and p.suffix == ".png")]


def check_plot_folder(out_dir: str | os.PathLike, overwrite: bool) -> Path:
    """Refuse a destination that is not a folder of figures (``RunError``, one line): a file; the filesystem root, a
    source checkout or package (:func:`~sb3_aen.workflows.io.check_not_root_or_source`); a run folder, an export or a
    team (their own files sit there); a symlink, unless to an earlier plot folder (one holding its figures: where a
    ``latest`` link points); a folder whose figures of these names exist (without ``overwrite``) or are not PNG
    images (never replaced)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise RunError(f"--out {out} is a file; give a folder for the figures")
    if out.is_symlink() and not (out.is_dir() and _figures_in(out)):
        # a link leads the figures into whatever folder it names (a data folder); only an earlier plot's is followed
        raise RunError(f"--out {out} is a symlink to {out.resolve()}, which holds no earlier figures; give that folder "
                       "itself, or a new one")
    check_not_root_or_source(out, "--out", "figures")
    if out.is_dir():
        marks = {"run.json": "a run folder", "manifest.json": "an export or a team checkpoint"}
        for name, what in marks.items():
            if (out / name).exists():
                raise RunError(f"--out {out} is {what} ({name}); write the figures into a folder of their own")
        existing = _figures_in(out)
        not_png = [p.name for p in existing if not _is_png(p)]
        if not_png:
            raise RunError(f"--out {out}: {', '.join(not_png)} is not a PNG figure; it is never replaced. Choose "
                           "another folder")
        if existing and not overwrite:
            raise RunError(f"--out {out} already holds {', '.join(sorted(p.name for p in existing))}; pass --overwrite "
                           "to replace earlier figures, or choose another folder")
    return out


def plot_runs(
    run_dirs: Sequence[str | os.PathLike],
    out_dir: str | os.PathLike,
    x: str = "episode",
    smooth: int = 20,
    trajectories: bool = True,
    scripted: bool = False,
    overwrite: bool = False,
) -> list[Path]:
    """All figures for ``run_dirs`` into ``out_dir``: ``learning_curves.png``, ``learning_curves_<algo>.png`` (for
    an algorithm with several seeds), ``eval_curves.png`` and (two-arm lift runs) ``height_trajectories.png``.
    Returns the files written. ``out_dir`` is a folder of figures (:func:`check_plot_folder`): an earlier
    figure of the same name is replaced only with ``overwrite``."""
    if not run_dirs:
        raise RunError("give at least one run folder to plot")
    runs = [read_run(p, require_model=False) for p in run_dirs]
    if trajectories:  # the height figure loads the lift runs' models: an algorithm's missing extra, before any figure
        for algo in sorted({r.algo for r in runs if r.env == "two_arm_lift"}):
            registry.get(algo).load()
    out = check_plot_folder(out_dir, overwrite)
    written = [plot_learning_curves(runs, out / "learning_curves.png", x=x, smooth=smooth)]
    for group in group_runs(runs).values():
        if len(group) > 1:
            name = group[0].algo + ("_finetuned" if group[0].manifest.get("deltas") else "")
            written.append(plot_seed_curves(group, out / f"learning_curves_{name}.png", x=x, smooth=smooth))
    ev = plot_eval_curves(runs, out / "eval_curves.png")
    if ev is not None:
        written.append(ev)
    lift = [r for r in runs if r.env == "two_arm_lift"]
    if trajectories and lift:
        fig8 = _height_figure(lift, out / "height_trajectories.png", scripted)
        if fig8 is not None:
            written.append(fig8)
    return written


def _height_figure(lift: Sequence[RunInfo], path: Path, scripted: bool) -> Path | None:
    traj: dict[str, list[float | None]] = {}
    for run in lift:
        try:
            heights = episode_heights(run, rollout=True)
        except RunError:
            heights = None  # e.g. an interrupted run without a final checkpoint
        if heights:
            traj[f"{run_label(run)}, seed {run.seed}"] = heights
    if scripted:
        traj["scripted reference lift"] = scripted_heights(lift[0].backend)
    if not traj:
        return None
    dt = 1.0 / float(lift[0].env_kwargs.get("control_freq", 4))
    return plot_height_trajectories(traj, path, dt=dt)
