"""The fresh judge of issue 36: starts no decision has been tuned on, and the nominal start under three perturbations.

Starts 0-19 of the reference bank have steered every choice since issue 14 (the recipe, the screens, the shipped
team), so they no longer measure what a new team will do. From issue 36 on a study judges each checkpoint on:

- the reference physics, deterministic actions (as ``sb3-aen evaluate --physics reference``);
- the nominal start, then the perturbed starts ``--first`` .. ``--first + --starts - 1`` (default 20-69) of the
  training bank at ``init_noise=1.0``;
- ``probe_robustness.py``'s conditions ``noise0.01`` (N(0, 0.01) rad on every observed joint angle), ``delay1``
  (one-step action delay) and ``friction0.7`` (the pot's friction x0.7), each at the nominal start.

A checkpoint **holds the lift** when it lifts the nominal start, at least ``--hold`` (default 45) of the 50 starts,
and the nominal start under every condition. With ``--early-exit`` the judging of a checkpoint stops as soon as
it cannot hold any more (the nominal start failed, or more than ``starts - hold`` starts failed): the verdict is
the same and a failing checkpoint costs a fraction of a passing one.

Each verdict is cached beside its checkpoint as ``judge_fresh.json`` (with the settings it was judged under: a
rerun with other settings judges again), so a rerun only judges what is new. Writes ``--out`` (markdown, and the
same name with ``.json``) with one row per checkpoint and the command.

    python benchmarks/fresh_judge.py docs/results/study_local/teams/aen_td3_local_seed{0..9} --early-exit \\
        --out docs/results/study_local/fresh_judge.md
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from probe_robustness import CONDITIONS, _evaluate
from sb3_aen.common.files import atomic_write, write_table_and_record
from sb3_aen.workflows.evaluation import (
    ACTORS,
    JUDGE_INIT_NOISE,
    evaluate_policy,
    load_run_policy,
    make_eval_env,
    run_env_kwargs,
)
from sb3_aen.workflows.runs import read_run

RECORD = "judge_fresh.json"
FRESH_CONDITIONS = ("noise0.01", "delay1", "friction0.7")


def settings_of(args: argparse.Namespace) -> dict[str, Any]:
    settings = {"physics": "reference", "first": args.first, "starts": args.starts, "hold": args.hold,
                "conditions": list(args.conditions), "early_exit": bool(args.early_exit)}
    if args.actor != "average":  # only then: verdicts cached before the option keep matching
        settings["actor"] = args.actor
    return settings


def judge(checkpoint: Path, settings: dict[str, Any]) -> dict[str, Any]:
    """One checkpoint's verdict (see the module docstring)."""
    run = read_run(checkpoint)
    backend, kwargs = run_env_kwargs(run, None, physics="reference")
    t0 = time.perf_counter()
    record: dict[str, Any] = {"checkpoint": _portable(checkpoint), "settings": settings, "nominal": None,
                              "starts_lifted": None, "starts_judged": 0, "conditions": {}}
    need_fail = settings["starts"] - settings["hold"]  # more failed starts than this: it cannot hold
    actor = settings.get("actor", "average")

    def finish(holds: bool) -> dict[str, Any]:
        record.update(holds=holds, wall_s=round(time.perf_counter() - t0, 1))
        return record

    env = make_eval_env(run, backend, kwargs)
    try:
        record["nominal"] = bool(evaluate_policy(load_run_policy(run, env, actor), env, run.kind, 1, seed=0)["successes"])
    finally:
        env.close()
    if not record["nominal"] and settings["early_exit"]:
        return finish(False)
    env = make_eval_env(run, backend, {**kwargs, "init_noise": JUDGE_INIT_NOISE})
    try:
        policy = load_run_policy(run, env, actor)
        lifted = failed = 0
        for start in range(settings["first"], settings["first"] + settings["starts"]):
            ok = bool(evaluate_policy(policy, env, run.kind, seeds=[start])["successes"])
            lifted, failed = lifted + ok, failed + (not ok)
            record["starts_judged"] += 1
            if failed > need_fail and settings["early_exit"]:
                break
    finally:
        env.close()
    record["starts_lifted"] = lifted
    holds = record["nominal"] and failed <= need_fail
    by_name = {c.name: c for c in CONDITIONS}
    for name in settings["conditions"]:
        if not holds and settings["early_exit"]:
            break
        cond = by_name[name]
        _, cond_kwargs = run_env_kwargs(run, None, env_overrides=dict(cond.env_overrides or {}), physics="reference")
        ok = bool(_evaluate(run, backend, cond_kwargs, cond, [0], noise_seed=0, actor=actor)["successes"])
        record["conditions"][name] = ok
        holds = holds and ok
    return finish(bool(holds))


def _portable(path: Path) -> str:
    """The checkpoint relative to the working folder where it lies under it (records are committed)."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def record_name(settings: dict[str, Any]) -> str:
    """Where a checkpoint's verdict is cached: ``judge_fresh.json``, ``judge_fresh_online.json`` for ``--actor online``."""
    return RECORD if settings.get("actor", "average") == "average" else RECORD.replace(".json", f"_{settings['actor']}.json")


def cached_or_judged(checkpoint: Path, settings: dict[str, Any], rejudge: bool) -> dict[str, Any]:
    path = checkpoint / record_name(settings)
    if path.is_file() and not rejudge:
        record = json.loads(path.read_text())
        if record.get("settings") == settings:
            return record
    record = judge(checkpoint, settings)
    atomic_write(path, json.dumps(record, indent=1))
    return record


def _cell(record: dict[str, Any], settings: dict[str, Any]) -> str:
    if not record["nominal"]:
        return "no"
    text = f"{record['starts_lifted']}/{record['starts_judged']}"
    if record["starts_judged"] < settings["starts"]:
        text += " (stopped)"
    return f"**{text}**" if record["holds"] else text


def format_table(records: list[dict[str, Any]], settings: dict[str, Any], command: str) -> str:
    first, last = settings["first"], settings["first"] + settings["starts"] - 1
    lines = [
        "# The fresh judge (issue 36)",
        "",
        "Written by `benchmarks/fresh_judge.py`:",
        "",
        "```bash",
        command,
        "```",
        "",
        f"Reference physics, deterministic: the nominal start, the perturbed starts {first}-{last} of the training bank, "
        f"and the nominal start under {', '.join(settings['conditions'])}. **Bold**: holds the lift (nominal, "
        f">= {settings['hold']}/{settings['starts']} starts, every condition)"
        + ("; `(stopped)`: judging stopped once it could not hold." if settings["early_exit"] else "."),
        "",
        "| checkpoint | nominal | starts lifted | " + " | ".join(settings["conditions"]) + " | holds | wall (s) |",
        "|---|---|---|" + "---|" * len(settings["conditions"]) + "---|---|",
    ]
    for r in records:
        conds = [("yes" if r["conditions"][c] else "no") if c in r["conditions"] else "-" for c in settings["conditions"]]
        lines.append(f"| `{r['checkpoint']}` | {'yes' if r['nominal'] else 'no'} | {_cell(r, settings)} | "
                     + " | ".join(conds) + f" | {'yes' if r['holds'] else 'no'} | {r['wall_s']:.0f} |")
    lines += ["", f"Holding: {sum(r['holds'] for r in records)} of {len(records)} checkpoints."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoints", nargs="+", type=Path, help="run folders (a run, its best/, a snapshot)")
    p.add_argument("--first", type=int, default=20, help="first start judged (default 20: 0-19 have steered choices)")
    p.add_argument("--starts", type=int, default=50, help="perturbed starts judged (default 50)")
    p.add_argument("--hold", type=int, default=45, help="starts that must be lifted to hold (default 45 of 50)")
    p.add_argument("--conditions", nargs="*", default=list(FRESH_CONDITIONS),
                   choices=[c.name for c in CONDITIONS if c.name != "none"])
    p.add_argument("--early-exit", action="store_true", help="stop judging a checkpoint once it cannot hold")
    p.add_argument("--actor", choices=ACTORS, default="average",
                   help="average (default): the actor a run hands out; online: a run with actor_average_rate judged "
                        "as if trained without it (its training is the same)")
    p.add_argument("--rejudge", action="store_true", help="ignore cached verdicts")
    p.add_argument("--out", type=Path, help="write the table here (markdown) and its records beside it (.json)")
    args = p.parse_args(argv)
    if not 0 < args.hold <= args.starts:
        p.error(f"--hold must be between 1 and --starts ({args.starts}), got {args.hold}")
    if args.first < 0:
        p.error(f"--first must be >= 0, got {args.first}")
    settings = settings_of(args)
    records = []
    for checkpoint in args.checkpoints:
        record = cached_or_judged(checkpoint, settings, args.rejudge)
        print(f"{checkpoint}: {_cell(record, settings)}, holds {record['holds']} ({record['wall_s']:.0f} s)", flush=True)
        records.append(record)
    given = argv if argv is not None else sys.argv[1:]
    command = "python benchmarks/fresh_judge.py " + shlex.join(os.fspath(a) for a in given)
    text = format_table(records, settings, command)
    print(text)
    if args.out is not None:
        write_table_and_record(args.out, text, {"settings": settings, "records": records})
    return 0


if __name__ == "__main__":
    sys.exit(main())
