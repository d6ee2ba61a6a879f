"""Learning study on the two-arm lift (issue 8): centralized TD3, AEN-TD3 and ITD3 over several seeds.

Built on ``sb3-aen seeds`` (:func:`sb3_aen.workflows.seeds.run_seeds`): every (algorithm, seed) is an ordinary run
folder ``<out>/<algo>_seed<N>/`` trained with the committed ``zoo_hyperparams/<algo>.yml``. Seeds run in parallel
processes (``--jobs``, one torch thread each), interleaved across algorithms so that a study stopped early has
comparable seeds of each. A finished seed is never rerun; an interrupted one (Ctrl-C / SIGTERM) continues from its
checkpoint with ``--resume``, so the study can span several working sessions. It writes one table
(``<out>/learning_table.md``) and the learning-curve figure (``<out>/learning_curves.png``).

    python benchmarks/bench_learning.py --algos aen_td3 td3 itd3 --seeds 0-2 --jobs 2 --out runs/study --resume
    python benchmarks/bench_learning.py --report --out runs/study        # table + figure from what is there
    python benchmarks/bench_learning.py ... --set aen_objective=q+observed --tag observed   # a variant, own folders
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from sb3_aen.workflows.io import read_json
from sb3_aen.workflows.runs import RunError, read_run
from sb3_aen.workflows.seeds import parse_seeds, run_seeds, seed_dir, seed_result

LABELS = {"td3": "TD3 (centralized)", "aen_td3": "AEN-TD3", "itd3": "ITD3"}


def _study_dirs(out: Path, algo: str, tag: str) -> Path:
    return out / (f"{algo}_{tag}" if tag else algo)


def run_study(args: argparse.Namespace) -> None:
    out = Path(args.out)
    seeds = parse_seeds(args.seeds)
    tasks = [(algo, s) for s in seeds for algo in args.algos]  # interleaved: seed 0 of each first

    def one(task: tuple[str, int]) -> dict[str, Any]:
        algo, seed = task
        return run_seeds(
            algo,
            [seed],
            _study_dirs(out, algo, args.tag),
            jobs=1,
            timesteps=args.timesteps,
            resume=args.resume,
            overrides=args.set,
            eval_freq=args.eval_freq,
            verbose=1,
        )

    # Threads only wait: each run_seeds call trains in its own (spawned) process.
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        for result in pool.map(one, tasks):
            row = result["runs"][0]
            print(f"{result['algo']} seed {row['seed']}: {row['status']} success={row.get('success')}", flush=True)


def _eval_rows(run_dir: Path) -> list[dict[str, Any]]:
    path = run_dir / "evaluations.json"
    if not path.is_file():
        return []
    data = read_json(path)
    return list(data.get("evaluations", data if isinstance(data, list) else []))


def summarize(out: Path, algos: list[str], seeds: list[int], tag: str) -> list[dict[str, Any]]:
    table = []
    for algo in algos:
        root = _study_dirs(out, algo, tag)
        rows = [seed_result(seed_dir(root, algo, s), s) for s in seeds]
        # A seed counts as trained when it has noise-free evaluations, even if its process died before it could
        # save (status "running"/"broken"): its evaluations are still what it reached.
        present = [r for r in rows if r["status"] in ("complete", "interrupted") or _eval_rows(Path(r["run"]))]
        finals, heights, tilts, violations, firsts, steps, best = [], [], [], [], [], [], []
        for r in present:
            run_dir = Path(r["run"])
            evals = _eval_rows(run_dir)
            final = {}
            if r["status"] in ("complete", "interrupted"):
                final = read_run(run_dir, require_model=False).manifest.get("final_evaluation") or {}
            last = final or (evals[-1] if evals else {})
            if last.get("return") is not None:
                finals.append(float(last["return"]))
            if last.get("final_height") is not None:
                heights.append(float(last["final_height"]))
            if last.get("max_tilt") is not None:
                tilts.append(float(last["max_tilt"]))
            if last.get("safety_stop") is not None:
                violations.append(float(last["safety_stop"]))
            if evals:
                best.append(max(float(e.get("max_height", e.get("final_height", 0.0)) or 0.0) for e in evals))
            first = next((int(e["timesteps"]) for e in evals if float(e.get("success") or 0) >= 0.5), None)
            if first is not None:
                firsts.append(first)
            steps.append(max([int(r.get("num_timesteps") or 0)] + [int(e["timesteps"]) for e in evals]))
        med = (lambda v: statistics.median(v) if v else None)
        table.append(
            dict(
                algo=algo,
                label=LABELS.get(algo, algo),
                seeds=len(seeds),
                trained=len(present),
                complete=sum(r["status"] == "complete" for r in rows),
                successes=sum(bool(r.get("success")) for r in present),
                ever_succeeded=len(firsts),
                median_first_success=med(firsts),
                median_steps=med(steps),
                final_return=med(finals),
                final_height=med(heights),
                best_height=med(best),
                max_tilt=med(tilts),
                violation_rate=(sum(violations) / len(violations)) if violations else None,
            )
        )
    return table


def format_table(table: list[dict[str, Any]]) -> str:
    def f(v: Any, fmt: str = "{:.3f}") -> str:
        return "-" if v is None else fmt.format(v)

    lines = [
        "| algorithm | seeds trained / planned | steps per seed (median) | successes (final noise-free eval) | "
        "seeds with any noise-free success | median steps to first success | final eval return | final pot height (m) | "
        "best eval pot height (m) | max tilt (rad) | safety stop in final eval |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in table:
        lines.append(
            f"| {r['label']} | {r['trained']} / {r['seeds']} | {f(r['median_steps'], '{:.0f}')} | "
            f"{r['successes']} of {r['trained']} | {r['ever_succeeded']} | {f(r['median_first_success'], '{:.0f}')} | "
            f"{f(r['final_return'], '{:.1f}')} | {f(r['final_height'])} | {f(r['best_height'])} | {f(r['max_tilt'])} | "
            f"{f(r['violation_rate'], '{:.0%}')} |"
        )
    return "\n".join(lines)


def report(args: argparse.Namespace) -> None:
    out = Path(args.out)
    seeds = parse_seeds(args.seeds)
    table = summarize(out, args.algos, seeds, args.tag)
    text = format_table(table)
    print(text)
    suffix = f"_{args.tag}" if args.tag else ""
    (out / f"learning_table{suffix}.md").write_text(text + "\n")
    (out / f"learning_table{suffix}.json").write_text(json.dumps(table, indent=2))
    runs = []
    for algo in args.algos:
        for s in seeds:
            try:
                runs.append(read_run(seed_dir(_study_dirs(out, algo, args.tag), algo, s), require_model=False))
            except RunError:
                pass
    if runs:
        from sb3_aen.workflows.plotting import plot_learning_curves

        try:
            plot_learning_curves(runs, out / f"learning_curves{suffix}.png", x="timesteps",
                                 title="Two-arm lift: episode return while training")
        except RunError as exc:
            print(f"no figure: {exc}", file=sys.stderr)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=["aen_td3", "td3", "itd3"], choices=sorted(LABELS))
    parser.add_argument("--seeds", default="0-2", help="e.g. 0-2 or 0,3,5-9")
    parser.add_argument("--jobs", type=int, default=2, help="parallel training processes (one per core)")
    parser.add_argument("--timesteps", type=int, default=150_000)
    parser.add_argument("--eval-freq", type=int, default=5000)
    parser.add_argument("--out", default="runs/study")
    parser.add_argument("--resume", action="store_true", help="keep finished seeds, continue interrupted ones")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="hyperparameter overrides")
    parser.add_argument("--tag", default="", help="folder suffix for a variant (e.g. observed)")
    parser.add_argument("--report", action="store_true", help="only write the table and figure")
    args = parser.parse_args(argv)
    if not args.report:
        run_study(args)
    report(args)


if __name__ == "__main__":
    main()
