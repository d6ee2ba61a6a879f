"""``sb3-aen plot`` on any TensorBoard log folder: a team built with ``make_team`` / ``Coordinator`` on one's own
env, any SB3 model (issue 39 item 4).

A run folder of ``sb3-aen train`` carries ``run.json`` and its CSV logs (:mod:`sb3_aen.workflows.plotting`); a team
trained in Python logs only what SB3 logs, to TensorBoard: with ``tensorboard_log=DIR`` each agent writes
``DIR/<tb_log_name>_<agent>_<n>/events.out.tfevents.*`` (``rollout/ep_rew_mean``, ``train/critic_loss``,
``train/actor_loss``, ``train/aen_loss``, ...). Given such a folder, ``plot`` draws ``tensorboard_scalars.png``: one
panel per scalar tag, one line per event folder (an agent, a seed), against the env steps SB3 logged them at.

Reading the event files needs the ``tensorboard`` package (which SB3 needs to write them).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

from sb3_aen.workflows.plotting import TENSORBOARD_FIGURE, _plt, _save, check_plot_folder
from sb3_aen.workflows.runs import RUN_MANIFEST, RunError

FIGURE = TENSORBOARD_FIGURE
#: drawn first, in this order, where present; the other scalar tags follow alphabetically
PREFERRED_TAGS = ("rollout/ep_rew_mean", "rollout/ep_len_mean", "eval/mean_reward", "train/critic_loss",
                  "train/actor_loss", "train/aen_loss")
EVENTS = "events.out.tfevents."


def event_folders(root: str | os.PathLike) -> list[Path]:
    """The folders under ``root`` (``root`` included) that hold TensorBoard event files, sorted."""
    root = Path(root)
    return sorted({p.parent for p in root.rglob(f"{EVENTS}*") if p.is_file()})


def is_tensorboard_folder(path: str | os.PathLike) -> bool:
    """A folder with event files that is not an ``sb3-aen train`` run folder (those are plotted from their CSVs)."""
    path = Path(path)
    return path.is_dir() and not (path / RUN_MANIFEST).is_file() and bool(event_folders(path))


def read_scalars(folder: Path) -> dict[str, tuple[list[int], list[float]]]:
    """``{tag: (steps, values)}`` of every scalar in ``folder``'s event files."""
    try:
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # heavy: tensorboard
    except ImportError:
        raise RunError("reading TensorBoard logs needs the tensorboard package: pip install tensorboard") from None
    events = EventAccumulator(str(folder), size_guidance={"scalars": 0})  # 0: keep every point
    events.Reload()
    out = {}
    for tag in events.Tags().get("scalars", []):
        points = events.Scalars(tag)
        out[tag] = ([int(p.step) for p in points], [float(p.value) for p in points])
    return out


def _ordered(tags: set[str], wanted: Sequence[str] | None) -> list[str]:
    if wanted:
        missing = [t for t in wanted if t not in tags]
        if missing:
            raise RunError(f"--tags {', '.join(missing)}: not in the logs (they have: {', '.join(sorted(tags))})")
        return list(wanted)
    return [t for t in PREFERRED_TAGS if t in tags] + sorted(tags - set(PREFERRED_TAGS))


def _smoothed(values: list[float], window: int) -> list[float]:
    if window <= 1:
        return values
    out, total = [], 0.0
    for i, v in enumerate(values):
        total += v
        if i >= window:
            total -= values[i - window]
        out.append(total / min(i + 1, window))
    return out


def plot_tensorboard(roots: Sequence[str | os.PathLike], out_dir: str | os.PathLike, tags: Sequence[str] | None = None,
                     smooth: int = 1, overwrite: bool = False, max_panels: int = 12) -> list[Path]:
    """``out_dir/tensorboard_scalars.png`` from the event files under ``roots`` (see the module docstring).

    :param tags: the scalar tags to draw (default: the preferred ones present, then the others, ``max_panels`` at most).
    :param smooth: moving-mean window in logged points (1: as logged).
    """
    lines: dict[str, dict[str, tuple[list[int], list[float]]]] = {}
    for root in roots:
        folders = event_folders(root)
        if not folders:
            raise RunError(f"{root}: neither a run folder ({RUN_MANIFEST}) nor a folder of TensorBoard logs "
                           f"({EVENTS}* files); give the tensorboard_log folder of a team or model")
        for folder in folders:
            label = str(Path(root).name if folder == Path(root) else Path(Path(root).name) / folder.relative_to(root))
            scalars = read_scalars(folder)
            if scalars:
                lines[label] = scalars
    if not lines:
        raise RunError(f"{', '.join(map(str, roots))}: the event files hold no scalars yet")
    chosen = _ordered({t for scalars in lines.values() for t in scalars}, tags)[:max_panels]
    out = check_plot_folder(out_dir, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    plt = _plt()
    cols = min(3, len(chosen))
    rows = math.ceil(len(chosen) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.2 * rows), squeeze=False)
    for ax, tag in zip(axes.flat, chosen, strict=False):
        for label, scalars in lines.items():
            if tag in scalars:
                steps, values = scalars[tag]
                ax.plot(steps, _smoothed(values, smooth), label=label, lw=1.3)
        ax.set_title(tag, fontsize=10)
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(chosen):]:
        ax.set_visible(False)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)), fontsize=8, bbox_to_anchor=(0.5, -0.02))
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return [_save(fig, out / FIGURE)]
