"""The sample-efficiency figure of issue 14: at which budget do a study's seeds hold the lift?

A study run with ``bench_learning.py --snapshot-freq N`` keeps a checkpoint of every seed every N steps
(``RUN/snapshots/<steps>/``, each an ordinary run folder). This script judges each of them like the study judges
its final checkpoints (``bench_learning.py --report --judge-physics reference --judge-starts 20``): the nominal
start and the perturbed starts ``0 .. starts-1``. A checkpoint *holds the lift* when it lifts at the nominal start
and on at least ``--hold`` (default 90 %) of the starts.

To spend the CPU where it decides something, the starts are judged only for checkpoints that lift at the nominal
start (one that does not cannot hold the lift); their cells read ``no``. At the run's final budget the final
checkpoint is judged (the study's own "final" columns, cached in the run folder), not the snapshot. Every judgement
is cached next to the checkpoint under the name ``sb3-aen evaluate`` gives it, so a rerun (or a longer study)
only judges what is new.

Writes ``<out>/sample_efficiency[_<tag>].md`` / ``.json`` (per seed and budget: ``no`` or starts lifted; per
algorithm and budget: seeds lifting at the nominal start and seeds holding the lift; the smallest budget at which
``--need`` seeds hold it) and the figure ``<out>/sample_efficiency[_<tag>].png``.

    python benchmarks/judge_snapshots.py --out ../sb3_aen_study4 --algos aen_td3 td3 itd3 --seeds 0-9
    python benchmarks/judge_snapshots.py --out ../sb3_aen_study4 --algos aen_td3 td3 --seeds 0-2 --tag paper
    python benchmarks/judge_snapshots.py --out ../sb3_aen_study5 --algos aen_td3 --tag local --budgets 10000 20000
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from bench_learning import LABELS, _study_dirs, cached_evaluation
from sb3_aen.common.files import atomic_path, atomic_write
from sb3_aen.workflows.evaluation import evaluate_run
from sb3_aen.workflows.runs import SNAPSHOTS_DIR, RunError, read_run
from sb3_aen.workflows.seeds import parse_seeds, seed_dir


def checkpoints_of(run_dir: Path) -> dict[int, Path]:
    """``{steps: checkpoint folder}``: the snapshots, and the final checkpoint at the run's own budget once complete."""
    found: dict[int, Path] = {}
    snapshots = run_dir / SNAPSHOTS_DIR
    if snapshots.is_dir():
        for folder in snapshots.iterdir():
            if folder.name.isdigit() and (folder / "run.json").is_file():
                found[int(folder.name)] = folder
    try:
        run = read_run(run_dir)
    except RunError:  # still training (or never saved): its snapshots are what it has
        return dict(sorted(found.items()))
    if run.status == "complete":
        found[int(run.num_timesteps)] = run_dir
    return dict(sorted(found.items()))


def judge(checkpoint: Path, physics: str, starts: int, hold: float) -> dict[str, Any]:
    """One cell: ``lifts`` (nominal start), ``starts_lifted`` (``None``: not judged, the nominal start failed),
    ``holds``, ``judged`` (whether anything was evaluated now rather than read from the cache) and its wall time."""
    t0 = time.perf_counter()
    full = cached_evaluation(checkpoint, physics, starts) if starts else None
    nominal = full or cached_evaluation(checkpoint, physics, 0)
    judged = nominal is None
    if nominal is None:
        nominal = evaluate_run(checkpoint, physics=physics)
    lifts = float(nominal.get("success") or 0.0) >= 0.5
    lifted = None
    if lifts and starts:
        if full is None:
            full, judged = evaluate_run(checkpoint, physics=physics, starts=starts), True
        lifted = int(full["starts"]["successes"])
    holds = lifts and (not starts or (lifted or 0) >= math.ceil(hold * starts - 1e-9))
    return dict(lifts=lifts, starts_lifted=lifted, starts=starts, holds=holds, judged=judged,
                final_height=float(nominal.get("final_height") or 0.0), wall_s=round(time.perf_counter() - t0, 1))


def judge_study(out: Path, algos: list[str], seeds: list[int], tag: str, physics: str, starts: int,
                hold: float, budgets: set[int] | None = None) -> dict[str, dict[int, dict[int, dict[str, Any]]]]:
    """``{algo: {seed: {steps: cell}}}`` for every seed folder present (only the checkpoints at ``budgets``, when
    given), printing a line per checkpoint judged."""
    cells: dict[str, dict[int, dict[int, dict[str, Any]]]] = {}
    for algo in algos:
        for seed in seeds:
            run_dir = seed_dir(_study_dirs(out, algo, tag), algo, seed)
            for steps, checkpoint in checkpoints_of(run_dir).items():
                if budgets is not None and steps not in budgets:
                    continue
                cell = judge(checkpoint, physics, starts, hold)
                cells.setdefault(algo, {}).setdefault(seed, {})[steps] = cell
                if cell["judged"]:
                    shown = "no (nominal)" if cell["starts_lifted"] is None else f"{cell['starts_lifted']}/{starts}"
                    print(f"{algo} seed {seed} at {steps} steps: {shown} ({cell['wall_s']:.0f} s)", flush=True)
    return cells


def budgets_of(cells: dict[str, dict[int, dict[int, dict[str, Any]]]]) -> list[int]:
    return sorted({steps for per_seed in cells.values() for by_steps in per_seed.values() for steps in by_steps})


def per_budget(cells: dict[int, dict[int, dict[str, Any]]], budgets: list[int]) -> list[dict[str, Any]]:
    """Per budget: how many seeds have a checkpoint there, lift at the nominal start, hold the lift."""
    rows = []
    for steps in budgets:
        at = [by_steps[steps] for by_steps in cells.values() if steps in by_steps]
        rows.append(dict(steps=steps, seeds=len(at), lifting=sum(c["lifts"] for c in at),
                         holding=sum(c["holds"] for c in at)))
    return rows


def smallest_budget(rows: list[dict[str, Any]], need: int) -> int | None:
    """The smallest budget at which at least ``need`` seeds hold the lift (``None``: not reached)."""
    return next((r["steps"] for r in rows if r["holding"] >= need), None)


def _cell_text(cell: dict[str, Any] | None) -> str:
    if cell is None:
        return "."
    if cell["starts_lifted"] is None:
        return "yes" if cell["lifts"] else "no"
    text = f"{cell['starts_lifted']}/{cell['starts']}"
    return f"**{text}**" if cell["holds"] else text


def format_report(cells: dict[str, dict[int, dict[int, dict[str, Any]]]], need: int, physics: str, starts: int,
                  command: str) -> str:
    budgets = budgets_of(cells)
    head = " | ".join(f"{b // 1000}k" if b % 1000 == 0 else str(b) for b in budgets)
    lines = [
        "# Sample efficiency: when do the seeds hold the lift?",
        "",
        "Written by `benchmarks/judge_snapshots.py`:",
        "",
        "```bash",
        command,
        "```",
        "",
        f"Every checkpoint judged on physics `{physics}`, deterministic: the nominal start, and where that lifts the "
        f"perturbed starts 0-{starts - 1}. A cell is `no` where the nominal start fails (the starts are then not "
        "judged: it cannot hold the lift), else the starts lifted; **bold**: holds the lift (nominal + the starts' "
        "threshold); `.`: no checkpoint at that budget (still training). The last budget of a complete run is its "
        "final checkpoint.",
        "",
        "| algorithm | budget (env steps) | " + head + " |",
        "|---|---|" + "---|" * len(budgets),
    ]
    summary = []
    for algo, per_seed in cells.items():
        rows = per_budget(per_seed, budgets)
        label = LABELS.get(algo, algo)
        lines.append(f"| {label} | seeds lifting at the nominal start | "
                     + " | ".join(f"{r['lifting']} of {r['seeds']}" for r in rows) + " |")
        lines.append(f"| {label} | seeds holding the lift | "
                     + " | ".join(f"{r['holding']} of {r['seeds']}" for r in rows) + " |")
        reached = smallest_budget(rows, need)
        best = max(rows, key=lambda r: (r["holding"], -r["steps"]), default=None)
        if reached is not None:
            verdict = f"first at **{reached} steps**."
        elif best and best["holding"]:
            verdict = f"**not reached** (at most {best['holding']} of {best['seeds']}, first at {best['steps']} steps)."
        else:
            verdict = "**not reached** (no seed holds the lift at any budget)."
        summary.append(f"- {label}: {need} seeds holding the lift {verdict}")
    lines += ["", *summary, "", "Per seed:", "",
              "| algorithm | seed | " + head + " |", "|---|---|" + "---|" * len(budgets)]
    for algo, per_seed in cells.items():
        for seed, by_steps in sorted(per_seed.items()):
            lines.append(f"| {LABELS.get(algo, algo)} | {seed} | "
                         + " | ".join(_cell_text(by_steps.get(b)) for b in budgets) + " |")
    return "\n".join(lines)


def plot(cells: dict[str, dict[int, dict[int, dict[str, Any]]]], need: int, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    budgets = budgets_of(cells)
    fig, (ax_lift, ax_hold) = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for algo, per_seed in cells.items():
        rows = per_budget(per_seed, budgets)
        x = [r["steps"] / 1000 for r in rows]
        label = LABELS.get(algo, algo)
        (line,) = ax_lift.plot(x, [r["lifting"] for r in rows], "o-", label=label)
        ax_hold.plot(x, [r["holding"] for r in rows], "o-", color=line.get_color(), label=label)
    ax_hold.axhline(need, color="grey", ls="--", lw=1)
    ax_hold.text(x[0] if budgets else 0, need + 0.15, f"target: {need} seeds", color="grey", fontsize=8)
    ax_lift.set(xlabel="env steps (thousands)", ylabel="seeds", title="Lift at the nominal start")
    ax_hold.set(xlabel="env steps (thousands)", title="Hold the lift (nominal + perturbed starts)")
    for ax in (ax_lift, ax_hold):
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0)
    ax_hold.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="the study folder (bench_learning.py --out)")
    parser.add_argument("--algos", nargs="+", default=["aen_td3", "td3", "itd3"], choices=sorted(LABELS))
    parser.add_argument("--seeds", default="0-9", help="e.g. 0-9 or 0,3,5-9")
    parser.add_argument("--tag", default="", help="the study variant's folder suffix (bench_learning.py --tag)")
    parser.add_argument("--physics", choices=("reference", "fast"), default="reference", help="judge on this physics")
    parser.add_argument("--starts", type=int, default=20, help="perturbed starts 0..N-1 (default 20; 0: nominal only)")
    parser.add_argument("--hold", type=float, default=0.9,
                        help="share of the starts a checkpoint must lift to hold the lift (default 0.9: 18 of 20)")
    parser.add_argument("--need", type=int, default=8, help="seeds that must hold the lift (default 8, the target)")
    parser.add_argument("--budgets", type=int, nargs="+", metavar="STEPS",
                        help="judge only the checkpoints at these step counts (default: all), e.g. 10000 20000")
    args = parser.parse_args(argv)
    if args.budgets and any(b <= 0 for b in args.budgets):
        parser.error(f"--budgets must be step counts > 0, got {args.budgets}")
    if args.starts < 0:
        parser.error(f"--starts must be >= 0, got {args.starts}")
    if not 0.0 < args.hold <= 1.0:
        parser.error(f"--hold must be in (0, 1], got {args.hold}")
    out = Path(args.out)
    if not out.is_dir():
        parser.error(f"no study folder {out}")
    cells = judge_study(out, args.algos, parse_seeds(args.seeds), args.tag, args.physics, args.starts, args.hold,
                        set(args.budgets) if args.budgets else None)
    if not cells:
        parser.error(f"no checkpoints of {', '.join(args.algos)} seeds {args.seeds} under {out}")
    suffix = f"_{args.tag}" if args.tag else ""
    command = "python benchmarks/judge_snapshots.py " + shlex.join(argv if argv is not None else sys.argv[1:])
    text = format_report(cells, args.need, args.physics, args.starts, command)
    print(text)
    atomic_write(out / f"sample_efficiency{suffix}.md", text + "\n")
    data = {algo: {str(seed): {str(steps): cell for steps, cell in by_steps.items()} for seed, by_steps in per.items()}
            for algo, per in cells.items()}
    atomic_write(out / f"sample_efficiency{suffix}.json", json.dumps(dict(physics=args.physics, starts=args.starts,
                                                                         hold=args.hold, cells=data), indent=2))
    print(f"written: {plot(cells, args.need, out / f'sample_efficiency{suffix}.png')}")


if __name__ == "__main__":
    main()
