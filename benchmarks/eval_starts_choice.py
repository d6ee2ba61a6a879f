"""Cost and benefit of ``--eval-starts K`` (issue 36): does a ``best/`` chosen on K perturbed starts hold the lift?

For each committed seed of a study with snapshots (default issue 25's ten AEN-TD3 ``local`` seeds, snapshots every
10k steps), every snapshot is evaluated the way a run's periodic evaluation does it (``make_eval_fn``: the run's own
training env and physics, one episode seeded 0, plus the first K starts of the evaluation's own bank), with K up to
``--k``, and each episode is timed. Then, for each budget B, the ``best/`` a user stopping at B would have had is
picked among the snapshots up to B by each rule:

- ``nominal``: the old rule (nominal success, then return);
- ``starts K`` for K in ``--rules``: the new rule (:func:`sb3_aen.workflows.run_callbacks.evaluation_rank`) on the
  first K starts.

and judged by the study's own record (reference physics, nominal start + starts 0-19 of the training bank,
``evaluation_mujoco_reference_starts20.json`` beside each snapshot; no file: it failed at the nominal start): a
checkpoint holds the lift when it lifts the nominal start and at least 18 of the 20 starts. Selection and judgement
use disjoint starts (the evaluation's bank is drawn from another seed) and different physics.

The cost: each rule's share of a run's wall time, from the episode times measured here and the training rate of
a short team training on the study's settings measured in the same process (``--train-steps``), for the study's
evaluation schedules (``--eval-freq``, default 2000, the issue-25 study's, and 5000, the CLI's default).

    python benchmarks/eval_starts_choice.py --out docs/results/eval_starts      # all seeds, K up to 10

The cost is timed side by side: ``--train-steps`` of training, then one snapshot's evaluation, in the same process.
Per-checkpoint results are cached in ``<out>/eval_starts_cells.json`` (a rerun evaluates only what is missing).
Writes ``<out>/eval_starts.md`` and ``.json``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from sb3_aen.common.files import atomic_write
from sb3_aen.workflows.run_callbacks import evaluation_rank
from sb3_aen.workflows.evaluation import evaluate_policy, load_run_policy, make_eval_env, run_env_kwargs
from sb3_aen.workflows.holding_eval import eval_start_indices, starts_env_kwargs
from sb3_aen.workflows.runs import SNAPSHOTS_DIR, read_run
from sb3_aen.workflows.seeds import parse_seeds

JUDGE_FILE = "evaluation_mujoco_reference_starts20.json"
NOMINAL_JUDGE_FILE = "evaluation_mujoco_reference.json"
HOLD_STARTS = 18  # of 20: the study's threshold (judge_snapshots.py --hold 0.9)


def snapshots_of(run_dir: Path) -> dict[int, Path]:
    folder = run_dir / SNAPSHOTS_DIR
    return {int(p.name): p for p in sorted(folder.iterdir(), key=lambda p: int(p.name))
            if p.name.isdigit() and (p / "run.json").is_file()} if folder.is_dir() else {}


def judged_holds(checkpoint: Path) -> bool | None:
    """The study's verdict on ``checkpoint`` (None: it was never judged)."""
    full = checkpoint / JUDGE_FILE
    if full.is_file():
        record = json.loads(full.read_text())
        return bool(record["success"] >= 0.5 and record["starts"]["successes"] >= HOLD_STARTS)
    nominal = checkpoint / NOMINAL_JUDGE_FILE
    if nominal.is_file():  # judged at the nominal start only: it failed there, so it cannot hold
        return False if json.loads(nominal.read_text())["success"] < 0.5 else None
    return None


def evaluate_cell(checkpoint: Path, k: int) -> dict[str, Any]:
    """What a run's periodic evaluation computes for ``checkpoint``, per episode, timed."""
    run = read_run(checkpoint)
    backend, kwargs = run_env_kwargs(run, None, None, None, None)
    env = make_eval_env(run, backend, kwargs)
    starts_env = make_eval_env(run, backend, starts_env_kwargs(kwargs))
    try:
        policy = load_run_policy(run, env)
        t0 = time.perf_counter()
        nominal = evaluate_policy(policy, env, run.kind, 1, seed=0)
        t_nominal = time.perf_counter() - t0
        lifted, times = [], []
        for start in eval_start_indices(k):
            t0 = time.perf_counter()
            one = evaluate_policy(policy, starts_env, run.kind, seeds=[start])
            times.append(time.perf_counter() - t0)
            lifted.append(bool(one["successes"]))
    finally:
        env.close()
        starts_env.close()
    return {"success": nominal["success"], "return": nominal["return"], "starts_lifted_each": lifted,
            "episode_s": [t_nominal, *times], "holds": judged_holds(checkpoint)}


def row_of(cell: dict[str, Any], k: int) -> dict[str, Any]:
    """The evaluation row a run would have logged with ``--eval-starts k``."""
    row = {"success": cell["success"], "return": cell["return"]}
    if k:
        row["starts_lifted"] = sum(cell["starts_lifted_each"][:k])
    return row


def best_so_far(cells: dict[int, dict[str, Any]], budget: int, k: int) -> int | None:
    """The snapshot ``best/`` would hold at ``budget`` under the rule with ``k`` starts (0: the old nominal rule);
    ties keep the earlier, as the callback does."""
    best = None
    for steps in sorted(s for s in cells if s <= budget):
        if best is None or evaluation_rank(row_of(cells[steps], k)) > evaluation_rank(row_of(cells[best], k)):
            best = steps
    return best


def measure_train_rate(steps: int, seed: int = 0) -> float:
    """Env steps per second of an AEN-TD3 team on the study's settings (fast physics, perturbed starts), learning
    from its first steps (learning_starts=100) so that nearly every step pays a gradient step; no evaluation."""
    import tempfile

    from sb3_aen.workflows.training import train_run

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        train_run("aen_td3", seed, steps, Path(tmp) / "run",
                  overrides=["env_kwargs.physics=fast", "env_kwargs.init_noise=1.0", "learning_starts=100"],
                  eval_freq=10 * steps, eval_starts=0)
        return steps / (time.perf_counter() - t0)


def calibration(cells: dict[str, dict[int, dict[str, Any]]], k: int) -> dict[int, dict[str, int]]:
    """What the evaluation tells a user: per count of the first ``k`` starts held, how many snapshots the judge
    says hold the lift."""
    table: dict[int, dict[str, int]] = {}
    for by_steps in cells.values():
        for cell in by_steps.values():
            if cell["holds"] is None:
                continue
            row = table.setdefault(sum(cell["starts_lifted_each"][:k]), {"snapshots": 0, "hold": 0})
            row["snapshots"] += 1
            row["hold"] += bool(cell["holds"])
    return dict(sorted(table.items()))


def nominal_calibration(cells: dict[str, dict[int, dict[str, Any]]]) -> dict[bool, dict[str, int]]:
    """As :func:`calibration`, by the nominal start's success (what the evaluation said before issue 36)."""
    table = {True: {"snapshots": 0, "hold": 0}, False: {"snapshots": 0, "hold": 0}}
    for by_steps in cells.values():
        for cell in by_steps.values():
            if cell["holds"] is not None:
                row = table[bool(cell["success"] >= 0.5)]
                row["snapshots"] += 1
                row["hold"] += bool(cell["holds"])
    return {lifts: row for lifts, row in table.items() if row["snapshots"]}


def report(cells: dict[str, dict[int, dict[str, Any]]], rules: list[int], budgets: list[int], train_rate: float | None,
           eval_freqs: list[int], command: str, episode_s: float | None = None) -> tuple[str, dict[str, Any]]:
    """The tables; the cost from ``episode_s`` (timed beside ``train_rate``), else the cached episodes' mean."""
    times = [t for by_steps in cells.values() for c in by_steps.values() for t in c["episode_s"]]
    if episode_s is None:
        episode_s = sum(times) / len(times)
    table = []
    for k in rules:
        row: dict[str, Any] = {"rule": "nominal" if k == 0 else f"starts {k}", "k": k, "holding": {}}
        for budget in budgets:
            chosen = [best_so_far(by_steps, budget, k) for by_steps in cells.values()]
            verdicts = [cells[seed][s]["holds"] for seed, s in zip(cells, chosen, strict=True) if s is not None]
            row["holding"][budget] = {"holds": sum(v is True for v in verdicts),
                                      "judged": sum(v is not None for v in verdicts), "seeds": len(chosen)}
        per_eval_s = (1 + k) * episode_s
        if train_rate:
            row["eval_share"] = {f: per_eval_s / (f / train_rate + per_eval_s) for f in eval_freqs}
        row["eval_s"] = per_eval_s
        table.append(row)
    snapshots = {budget: sum(c[budget]["holds"] is True for c in cells.values() if budget in c) for budget in budgets}
    lines = [
        "# `--eval-starts K`: cost, and how often the `best/` it chooses holds the lift",
        "",
        "Written by `benchmarks/eval_starts_choice.py` (issue 36):",
        "",
        "```bash",
        command,
        "```",
        "",
        f"{len(cells)} seeds of issue 25's AEN-TD3 `local` study; each snapshot evaluated as a run's periodic "
        "evaluation would (the run's training env, fast physics, plus the first K starts of the evaluation's own bank); "
        "the `best/` a user stopping at each budget would have had, picked among the snapshots so far by each rule, "
        f"judged by the study's record (reference physics, nominal start + starts 0-19 of the training bank, holds at "
        f">= {HOLD_STARTS}/20). Cells: seeds whose `best/` holds.",
        "",
        "| rule | " + " | ".join(f"{b // 1000}k" for b in budgets) + " | one evaluation (s) | "
        + " | ".join(f"share of a run's wall time at `--eval-freq {f}`" for f in eval_freqs) + " |",
        "|---|" + "---|" * (len(budgets) + 1 + len(eval_freqs)),
        "| (the snapshot itself) | " + " | ".join(f"{snapshots[b]} of {len(cells)}" for b in budgets)
        + " |" + " |" * (1 + len(eval_freqs)),
    ]
    for row in table:
        share = " | ".join(f"{100 * row['eval_share'][f]:.1f} %" if "eval_share" in row else "-" for f in eval_freqs)
        lines.append(f"| {row['rule']} | " + " | ".join(f"{row['holding'][b]['holds']} of {row['holding'][b]['seeds']}"
                                                      for b in budgets) + f" | {row['eval_s']:.1f} | {share} |")
    lines += [
        "",
        f"Episode {episode_s:.2f} s; "
        + (f"training {train_rate:.1f} env steps/s (measured in the same process, one team, study settings); "
           if train_rate else "")
        + "share = one evaluation / (eval-freq steps of training + one evaluation).",
    ]
    k_max = max(rules)
    calib = calibration(cells, k_max)
    lines += [
        "",
        f"What one evaluation tells: snapshots by what the old evaluation said (the nominal start) and by the number "
        f"of the {k_max} evaluation starts they held, and how many of them the judge says hold the lift:",
        "",
        "| evaluation | snapshots | judged holding |",
        "|---|---|---|",
        *(f"| nominal {'lifts' if lifts else 'fails'} | {row['snapshots']} | {row['hold']} "
          f"({100 * row['hold'] / row['snapshots']:.0f} %) |" for lifts, row in nominal_calibration(cells).items()),
        *(f"| {held}/{k_max} starts held | {row['snapshots']} | {row['hold']} "
          f"({100 * row['hold'] / row['snapshots']:.0f} %) |" for held, row in sorted(calib.items(), reverse=True)),
    ]
    data = {"calibration": {str(k): v for k, v in calib.items()}, "rules": table,
            "snapshot_holds": snapshots, "episode_s": episode_s, "train_rate": train_rate,
            "eval_freqs": eval_freqs, "budgets": budgets}
    return "\n".join(lines) + "\n", data


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--teams", default="docs/results/study_local/teams", help="folder of <algo>_local_seed<N> runs")
    p.add_argument("--name", default="aen_td3_local_seed{seed}", help="run folder name pattern")
    p.add_argument("--seeds", default="0-9")
    p.add_argument("--k", type=int, default=10, help="starts evaluated per snapshot (rules use the first K of them)")
    p.add_argument("--rules", type=int, nargs="+", default=[0, 3, 5, 10], help="K of each rule (0: the old rule)")
    p.add_argument("--eval-freq", type=int, nargs="+", default=[2000, 5000])
    p.add_argument("--train-steps", type=int, default=600, help="steps of the training-rate measurement (0: skip)")
    p.add_argument("--out", default="docs/results/eval_starts")
    args = p.parse_args(argv)
    if max(args.rules) > args.k:
        p.error(f"--rules needs --k >= {max(args.rules)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cache = out / "eval_starts_cells.json"
    stored = json.loads(cache.read_text()) if cache.is_file() else {}
    cells: dict[str, dict[int, dict[str, Any]]] = {}
    for seed in parse_seeds(args.seeds):
        run_dir = Path(args.teams) / args.name.format(seed=seed)
        by_steps = {int(s): c for s, c in stored.get(str(seed), {}).items() if len(c["starts_lifted_each"]) >= args.k}
        for steps, folder in snapshots_of(run_dir).items():
            if steps not in by_steps:
                by_steps[steps] = evaluate_cell(folder, args.k)
                if by_steps[steps]["holds"] is None and steps == read_run(run_dir).num_timesteps:
                    by_steps[steps]["holds"] = judged_holds(run_dir)  # the final snapshot is the judged final checkpoint
                print(f"seed {seed} @ {steps}: nominal {by_steps[steps]['success']}, starts "
                      f"{sum(by_steps[steps]['starts_lifted_each'])}/{args.k}, judged holds {by_steps[steps]['holds']}",
                      flush=True)
                stored[str(seed)] = {str(s): c for s, c in by_steps.items()}
                atomic_write(cache, json.dumps(stored, indent=1))
        cells[str(seed)] = dict(sorted(by_steps.items()))
    budgets = sorted({s for c in cells.values() for s in c})
    rate = episode = None
    if args.train_steps:  # side by side: the training rate, then one snapshot's evaluation timed right after it
        rate = measure_train_rate(args.train_steps)
        seed, steps = next((s, max(c)) for s, c in cells.items() if c)
        timed = evaluate_cell(snapshots_of(Path(args.teams) / args.name.format(seed=seed))[steps], max(args.rules))
        episode = sum(timed["episode_s"]) / len(timed["episode_s"])
    command = "python benchmarks/eval_starts_choice.py " + shlex.join(argv if argv is not None else sys.argv[1:])
    text, data = report(cells, args.rules, budgets, rate, args.eval_freq, command.strip(), episode_s=episode)
    atomic_write(out / "eval_starts.md", text)
    atomic_write(out / "eval_starts.json", json.dumps(data, indent=1))
    print(text)


if __name__ == "__main__":
    main()
