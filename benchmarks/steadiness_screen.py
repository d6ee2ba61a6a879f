"""Issue 36 item 2's screen: which option keeps a learned lift from being unlearned.

Each option trains the same seeds with the study's settings (``docs/results/steadiness/run_screen.sh``: local
actors, fast physics, perturbed starts, 50k steps, snapshots every 5k) and every snapshot from 20k on is judged by
``fresh_judge.py`` (reference physics, nominal + starts 20-69 + three conditions; holds at >= 45/50). The figure of
merit is the share of those snapshots that hold. ``actor_average_rate`` changes nothing in training, so its runs
are also the baseline: judged with ``--actor online`` they are the same runs without the option.

Two kinds of rows (issue 36's sample-efficiency table): each **snapshot**'s verdict, and the **best/ a user would
have on stopping at each budget** (the best so far): the snapshot of the periodic evaluation ``best/`` keeps by
then (:func:`sb3_aen.workflows.run_callbacks.evaluation_rank`: the evaluation's starts held, then the nominal lift, then
the return; ties keep the earlier), judged by that snapshot's verdict. The average actor's evaluations are the
run's own ``evaluations.json``; the online actor's (what the run without the option would have logged) are
computed on each snapshot exactly as the periodic evaluation does (nominal start + the ``--eval-starts`` starts,
training physics) with ``--online-evaluations`` and cached beside the snapshot (``periodic_eval_online.json``).

A variant is ``LABEL=TAG[:ACTOR]``: the study's runs ``<study>/aen_td3_<TAG>/aen_td3_seed<N>``, judged with ACTOR
(``average``, the default: what the run hands out; ``online``: the cached ``judge_fresh_online.json``). Reads only
cached verdicts (run ``fresh_judge.py`` first; a snapshot not judged yet shows ``-``) and writes ``--out``
(markdown, and the same name with ``.json`` holding every verdict it read)::

    python benchmarks/steadiness_screen.py --study ../sb3_aen_steady --seeds 0-2 \\
        --variants baseline=localema:online ema0.0005=localema batch512=localb512 \\
        --out docs/results/steadiness/screen.md
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

from sb3_aen.common.files import atomic_write, write_table_and_record
from sb3_aen.workflows.seeds import parse_seeds

ACTOR_RECORDS = {"average": "judge_fresh.json", "online": "judge_fresh_online.json"}
ONLINE_EVALUATION = "periodic_eval_online.json"


def parse_variant(text: str) -> tuple[str, str, str]:
    label, sep, rest = text.partition("=")
    tag, _, actor = rest.partition(":")
    actor = actor or "average"
    if not sep or not label or not tag or actor not in ACTOR_RECORDS:
        raise argparse.ArgumentTypeError(f"a variant is LABEL=TAG[:average|online], got {text!r}")
    return label, tag, actor


def verdicts(study: Path, tag: str, actor: str, seed: int, first: int) -> dict[int, dict[str, Any] | None]:
    """``{steps: record or None (not judged)}`` for the seed's snapshots at ``first`` steps and later."""
    snapshots = study / f"aen_td3_{tag}" / f"aen_td3_seed{seed}" / "snapshots"
    out: dict[int, dict[str, Any] | None] = {}
    if not snapshots.is_dir():
        return out
    for folder in sorted(snapshots.iterdir(), key=lambda p: int(p.name) if p.name.isdigit() else -1):
        if not folder.name.isdigit() or int(folder.name) < first:
            continue
        record = folder / ACTOR_RECORDS[actor]
        out[int(folder.name)] = json.loads(record.read_text()) if record.is_file() else None
    return out


def run_dir_of(study: Path, tag: str, seed: int) -> Path:
    return study / f"aen_td3_{tag}" / f"aen_td3_seed{seed}"


def periodic_evaluation(snapshot: Path, actor: str) -> dict[str, Any]:
    """The row the run's periodic evaluation logs for ``snapshot``, with ``actor``'s deterministic actions."""
    # heavy: the env and the team, only with --online-evaluations
    from sb3_aen.workflows.evaluation import evaluate_policy, load_run_policy, make_eval_env, run_env_kwargs
    from sb3_aen.workflows.holding_eval import eval_start_indices, starts_env_kwargs
    from sb3_aen.workflows.runs import read_run

    parent = read_run(snapshot.parents[1], require_model=False)
    k = int(parent.manifest.get("eval_starts", 0))
    run = read_run(snapshot)
    backend, kwargs = run_env_kwargs(run, None, None, None, None)
    env, starts_env = make_eval_env(run, backend, kwargs), make_eval_env(run, backend, starts_env_kwargs(kwargs))
    try:
        policy = load_run_policy(run, env, actor=actor)
        nominal = evaluate_policy(policy, env, run.kind, 1, seed=0)
        held = sum(bool(evaluate_policy(policy, starts_env, run.kind, seeds=[i])["successes"])
                   for i in eval_start_indices(k))
    finally:
        env.close()
        starts_env.close()
    return {"timesteps": int(snapshot.name), "success": nominal["success"], "return": nominal["return"],
            "starts": k, "starts_lifted": held, "actor": actor}


def evaluation_rows(run_dir: Path, actor: str, compute: bool) -> dict[int, dict[str, Any]]:
    """``{steps: periodic evaluation row}`` of the run as ``actor`` would have logged them."""
    if actor == "average":
        record = run_dir / "evaluations.json"
        rows = json.loads(record.read_text())["evaluations"] if record.is_file() else []
        return {int(r["timesteps"]): r for r in rows}
    out = {}
    for snapshot in sorted((run_dir / "snapshots").glob("[0-9]*")) if (run_dir / "snapshots").is_dir() else []:
        cache = snapshot / ONLINE_EVALUATION
        if not cache.is_file() and compute and (snapshot / "run.json").is_file():
            atomic_write(cache, json.dumps(periodic_evaluation(snapshot, actor), indent=1))
        if cache.is_file():
            out[int(snapshot.name)] = json.loads(cache.read_text())
    return out


def best_so_far(rows: dict[int, dict[str, Any]], budget: int) -> int | None:
    """The step whose evaluation ``best/`` holds at ``budget`` (the callback's rule; ties keep the earlier)."""
    from sb3_aen.workflows.run_callbacks import evaluation_rank  # heavy: the workflows' callbacks import SB3

    best = None
    for steps in sorted(s for s in rows if s <= budget):
        if best is None or evaluation_rank(rows[steps]) > evaluation_rank(rows[best]):
            best = steps
    return best


def _cell(record: dict[str, Any] | None) -> str:
    if record is None:
        return "-"
    if not record["nominal"]:
        return "no"
    text = f"{record['starts_lifted']}/{record['starts_judged']}"
    return f"**{text}**" if record["holds"] else text


def build(study: Path, variants: list[tuple[str, str, str]], seeds: list[int], first: int,
          online_evaluations: bool = False) -> dict[str, Any]:
    rows = []
    for label, tag, actor in variants:
        for seed in seeds:
            every = verdicts(study, tag, actor, seed, 0)  # best/ can be a snapshot before `first`
            found = {k: v for k, v in every.items() if k >= first}
            evaluations = evaluation_rows(run_dir_of(study, tag, seed), actor, online_evaluations)
            best = {}
            for budget in sorted(found):
                step = best_so_far(evaluations, budget)
                best[str(budget)] = {"best_steps": step, "verdict": every.get(step) if step is not None else None}
            rows.append({"variant": label, "tag": tag, "actor": actor, "seed": seed,
                         "snapshots": {str(k): v for k, v in found.items()}, "best_so_far": best})
    summary = []
    for label, tag, actor in variants:
        judged = [r for row in rows if row["variant"] == label for r in row["snapshots"].values() if r is not None]
        holding = sum(bool(r["holds"]) for r in judged)
        summary.append({"variant": label, "tag": tag, "actor": actor, "judged": len(judged), "holding": holding,
                        "share": holding / len(judged) if judged else None})
    return {"first": first, "seeds": seeds, "rows": rows, "summary": summary}


def format_table(result: dict[str, Any], command: str) -> str:
    steps = sorted({int(k) for row in result["rows"] for k in row["snapshots"]})
    lines = [
        "# Steadiness screen (issue 36 item 2)",
        "",
        "Written by `benchmarks/steadiness_screen.py`:",
        "",
        "```bash",
        command,
        "```",
        "",
        f"Each cell: the fresh judge's verdict on the seed's snapshot (reference physics, nominal start + starts 20-69; "
        f"**bold**: holds, i.e. nominal, >= 45/50 and noise0.01 / delay1 / friction0.7 kept; `no`: drops the nominal "
        f"start; `-`: not judged yet). Figure of merit: the share of judged snapshots from {result['first'] // 1000}k "
        "on that hold.",
        "",
        "| variant | seed | " + " | ".join(f"{s // 1000}k" for s in steps) + " |",
        "|---|---|" + "---|" * len(steps),
    ]
    for row in result["rows"]:
        cells = [_cell(row["snapshots"].get(str(s))) for s in steps]
        lines.append(f"| {row['variant']} | {row['seed']} | " + " | ".join(cells) + " |")
    lines += ["", "The best/ a user would have on stopping at each budget (the best so far by the run's periodic "
              "evaluation: its starts held, then the nominal lift, then the return), judged by its snapshot's verdict; "
              "`(15k)`: the step it was taken at, when earlier than the budget.", "",
              "| variant | seed | " + " | ".join(f"{s // 1000}k" for s in steps) + " |",
              "|---|---|" + "---|" * len(steps)]
    for row in result["rows"]:
        cells = []
        for s in steps:
            entry = row.get("best_so_far", {}).get(str(s))
            if entry is None or entry["best_steps"] is None:
                cells.append("-")
                continue
            where = "" if entry["best_steps"] == s else f" ({entry['best_steps'] // 1000}k)"
            cells.append(_cell(entry["verdict"]) + where)
        lines.append(f"| {row['variant']} best/ | {row['seed']} | " + " | ".join(cells) + " |")
    lines += ["", "| variant | run (actor) | snapshots judged | holding | share |", "|---|---|---|---|---|"]
    for s in result["summary"]:
        share = "-" if s["share"] is None else f"{100 * s['share']:.0f} %"
        lines.append(f"| {s['variant']} | `aen_td3_{s['tag']}` ({s['actor']}) | {s['judged']} | {s['holding']} | {share} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--study", type=Path, required=True, help="the screen's study folder (bench_learning.py --out)")
    p.add_argument("--variants", nargs="+", type=parse_variant, required=True, metavar="LABEL=TAG[:ACTOR]")
    p.add_argument("--seeds", default="0-2", help="seeds (default 0-2)")
    p.add_argument("--from", dest="first", type=int, default=20000, help="first snapshot counted (default 20000)")
    p.add_argument("--out", type=Path, help="write the table here (markdown) and its records beside it (.json)")
    p.add_argument("--online-evaluations", action="store_true",
                   help="compute (and cache) the online actor's periodic evaluations for its best-so-far rows "
                        "(~10 s of fast physics per snapshot)")
    args = p.parse_args(argv)
    result = build(args.study, args.variants, parse_seeds(args.seeds), args.first, args.online_evaluations)
    given = argv if argv is not None else sys.argv[1:]
    text = format_table(result, "python benchmarks/steadiness_screen.py " + shlex.join(str(a) for a in given))
    print(text)
    if args.out is not None:
        write_table_and_record(args.out, text, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
