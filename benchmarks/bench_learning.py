"""Learning study on the two-arm lift (issue 8): centralized TD3, AEN-TD3 and ITD3 over several seeds.

Built on ``sb3-aen seeds`` (:func:`sb3_aen.workflows.seeds.run_seeds`): every (algorithm, seed) is an ordinary run
folder ``<out>/<algo>_seed<N>/`` trained with the committed ``sb3_aen/presets/<algo>.yml``. Seeds run in parallel
processes (``--jobs``, one torch thread each), interleaved across algorithms so that a study stopped early has
comparable seeds of each. A finished seed is never rerun; an interrupted one (Ctrl-C / SIGTERM) continues from its
checkpoint with ``--resume``, so the study can span several working sessions. It writes one table
(``<out>/learning_table.md``) and the learning-curve figure (``<out>/learning_curves.png``).

    python benchmarks/bench_learning.py --algos aen_td3 td3 itd3 --seeds 0-2 --jobs 2 --out runs/study --resume
    python benchmarks/bench_learning.py --report --out runs/study        # table + figure from what is there
    python benchmarks/bench_learning.py --seeds 0-9 --ray HEAD:6379 --out /shared/study --resume   # Ray (docs/cluster.md)
    python benchmarks/bench_learning.py ... --set aen_objective=q+observed --tag observed   # a variant, own folders
    python benchmarks/bench_learning.py --finetune BASE_RUN FINETUNED_RUN   # violation rates before / after
    python benchmarks/bench_learning.py --compare paper=RUN_A observed=RUN_B --figure variants.png
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from sb3_aen.common.files import atomic_path, atomic_write
from sb3_aen.envs.two_arm_lift.task import MAX_JOINT_SPEED
from sb3_aen.registry import REGISTRY, TEAM
from sb3_aen.workflows.io import read_csv, read_json
from sb3_aen.workflows.runs import RunError, read_run
from sb3_aen.workflows.seeds import parse_seeds, run_seeds, run_summary, seed_dir, seed_result

# every algorithm of the registry (issue 29: AEN-SAC, AEN-TQC, AEN-CrossQ beside the study's three)
LABELS = {spec.name: spec.label for spec in REGISTRY}
#: the team algorithms with an AEN (the AEN-error column); ITD3 and the centralized TD3 have none
WITH_AEN = {spec.name for spec in REGISTRY if spec.kind == TEAM and not spec.kwargs.get("independent")}


def _study_dirs(out: Path, algo: str, tag: str) -> Path:
    return out / (f"{algo}_{tag}" if tag else algo)


def run_study(args: argparse.Namespace) -> None:
    if args.ray is not None:
        from sb3_aen.workflows.cluster import ray_session

        with ray_session(None if args.ray is True else args.ray):  # one driver connection for the whole study
            _run_study(args)
    else:
        _run_study(args)


def _run_study(args: argparse.Namespace) -> None:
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
            snapshot_freq=args.snapshot_freq,
            verbose=1,
            ray=args.ray,
            ray_cpus=args.ray_cpus,
        )

    # Threads only wait: each run_seeds call trains in its own (spawned) process, or a Ray task; with Ray all are
    # submitted at once (in the interleaved order) and the cluster's CPUs decide how many run.
    with ThreadPoolExecutor(max_workers=len(tasks) if args.ray is not None else args.jobs) as pool:
        try:
            for result in pool.map(one, tasks):
                row = result["runs"][0]
                print(f"{result['algo']} seed {row['seed']}: {row['status']} success={row.get('success')}", flush=True)
        except KeyboardInterrupt:
            if args.ray is not None:  # remote seeds get no SIGINT from this terminal: stop them (checkpoints)
                from sb3_aen.workflows.cluster import cancel_all

                cancel_all()
            raise


def _eval_rows(run_dir: Path) -> list[dict[str, Any]]:
    path = run_dir / "evaluations.json"
    if not path.is_file():
        return []
    data = read_json(path)
    return list(data.get("evaluations", data if isinstance(data, list) else []))


def aen_error(run_dir: Path, last: int = 20_000) -> float | None:
    """The AEN's RMS error against the partner's true action over the run's last ``last`` training steps
    (both agents), as a fraction of the action bound (0.04 rad/s): from the ``aen/mse_vs_true`` logs, which
    are in (rad/s)^2. ``None`` without AEN logs."""
    cache = run_dir / AEN_ERROR_JSON
    logs = sorted((run_dir / "tb").glob("*/events.out.tfevents.*"))
    if not logs and cache.is_file():  # a study's record keeps the number, not the TensorBoard logs
        return read_json(cache).get("aen_error")
    try:
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    except ImportError:  # pragma: no cover - tensorboard comes with the test extras
        return None
    points: list[tuple[int, float]] = []
    for events in logs:
        acc = EventAccumulator(str(events), size_guidance={"scalars": 0})
        acc.Reload()
        if "aen/mse_vs_true" in acc.Tags().get("scalars", []):
            points += [(e.step, e.value) for e in acc.Scalars("aen/mse_vs_true")]
    if not points:
        return None
    end = max(step for step, _ in points)
    recent = [v for step, v in points if step > end - last]
    error = float(statistics.fmean(recent)) ** 0.5 / MAX_JOINT_SPEED
    atomic_write(cache, json.dumps({"aen_error": error, "last_steps": last, "source": "tb/aen/mse_vs_true"}, indent=2))
    return error


AEN_ERROR_JSON = "aen_error.json"
"""Where :func:`aen_error` keeps its number next to the run's logs (``collect_study_logs.sh`` copies it)."""


JUDGE: dict[str, Any] = {"physics": None, "starts": 0}
"""How the report judges checkpoints (``--judge-physics``, ``--judge-starts``); ``None``: the run's own physics."""


def checkpoint_evaluation(run_dir: Path, physics: str | None = None, starts: int | None = None) -> dict[str, Any]:
    """The noise-free evaluation of a finished run's saved checkpoint (``sb3-aen evaluate``, on the judge's physics
    and perturbed starts, :data:`JUDGE` unless given; cached in the run folder under the name ``evaluate`` gives it).
    The study's "final" columns use it rather than the run's last training-time evaluation: before sb3-aen 0.1's fix
    that one ran one gradient update before the saved weights, and on the lift's contact-rich physics one update can
    turn a lift into a drop. A snapshot folder (``RUN/snapshots/<steps>/``) is a run folder and is judged the same."""
    from sb3_aen.workflows.evaluation import evaluate_run

    physics = JUDGE["physics"] if physics is None else physics
    starts = int(JUDGE["starts"] if starts is None else starts)
    cached = cached_evaluation(run_dir, physics, starts)
    return cached if cached is not None else evaluate_run(run_dir, physics=physics, starts=starts)


def cached_evaluation(run_dir: Path, physics: str | None, starts: int) -> dict[str, Any] | None:
    """The evaluation ``checkpoint_evaluation`` wrote earlier for this checkpoint and judge, if still current."""
    from sb3_aen.workflows.evaluation import evaluation_filename

    run = read_run(run_dir, require_model=False)
    cached = run_dir / evaluation_filename(run, run.backend, physics=physics, starts=starts)
    if cached.is_file():
        result = read_json(cached)
        if int(result.get("num_timesteps", -1)) == run.num_timesteps and result.get("backend") == run.backend:
            return result
    return None


def holds(result: dict[str, Any], min_starts: int) -> bool:
    """A checkpoint *holds the lift*: it lifts at the nominal start and on at least ``min_starts`` perturbed starts."""
    nominal = float(result.get("success") or 0.0) >= 0.5
    return nominal and (not result.get("starts") or int(result["starts"].get("successes", 0)) >= min_starts)


def recorded_result(run_dir: Path) -> dict[str, Any] | None:
    """A study's committed record (``collect_study_logs.sh``: docs/results/study_fast/) keeps each run's logs and the
    judgement of its final checkpoint, not its weights. Such a run is complete when its manifest says so and that
    judgement is cached for the report's judge: the report reads the judgement and never needs the weights, so the
    tables can be rebuilt from the record alone (a study folder lost with its machine loses only what was never
    judged)."""
    try:
        run = read_run(run_dir, require_model=False)
    except RunError:
        return None
    if run.status != "complete" or cached_evaluation(run_dir, JUDGE["physics"], int(JUDGE["starts"])) is None:
        return None
    return dict(run_summary(run), status="complete", weights_kept=False)


def seed_row(out: Path, algo: str, seed: int, tag: str) -> dict[str, Any]:
    """How far one seed got: status, steps, first noise-free success, best and final evaluation, AEN error."""
    r = seed_result(seed_dir(_study_dirs(out, algo, tag), algo, seed), seed)
    run_dir = Path(r["run"])
    if r["status"] == "broken":  # no weights: complete all the same if it is a judged run of a study's record
        r.update(recorded_result(run_dir) or {})
    evals = _eval_rows(run_dir)
    # A seed counts as trained when it has noise-free evaluations, even if its process died before it could
    # save (status "running"/"broken"): its evaluations are still what it reached.
    r["trained"] = r["status"] in ("complete", "interrupted") or bool(evals)
    final = {}
    r["starts_held"] = r["starts_n"] = r["starts_stopped"] = r["gap_drift"] = r["starts_gap_drift"] = None
    if r["status"] == "complete":
        final = checkpoint_evaluation(run_dir)
        r["success"] = float(final.get("success") or 0.0) >= 0.5
        if final.get("starts"):
            r["starts_held"], r["starts_n"] = int(final["starts"]["successes"]), int(final["starts"]["episodes"])
            # how the others failed: the safety limit (the grippers' gap off by more than delta) or a drop
            r["starts_stopped"] = int(final["starts"].get("safety_violations", 0))
            drifts = [e["max_gripper_dist_dev"] for e in final["starts"].get("episode_records", [])
                      if e.get("max_gripper_dist_dev") is not None]
            r["starts_gap_drift"] = statistics.median(drifts) if drifts else None
        # how far the grippers' gap drifted from its start (the safety limit stops the episode at delta)
        if final.get("max_gripper_dist_dev") is not None:
            r["gap_drift"] = float(final["max_gripper_dist_dev"])
    elif r["status"] == "interrupted":
        final = read_run(run_dir, require_model=False).manifest.get("final_evaluation") or {}
    last = final or (evals[-1] if evals else {})
    for key in ("return", "final_height", "max_tilt", "safety_stop"):
        r[f"final_{key}" if not key.startswith("final") else key] = None if last.get(key) is None else float(last[key])
    r["best_height"] = max((float(e.get("max_height", e.get("final_height", 0.0)) or 0.0) for e in evals), default=None)
    r["first_success"] = next((int(e["timesteps"]) for e in evals if float(e.get("success") or 0) >= 0.5), None)
    r["steps"] = max([int(r.get("num_timesteps") or 0)] + [int(e["timesteps"]) for e in evals])
    # keeping the lift while training: the periodic noise-free evaluations of the run's second half that lift
    late = [e for e in evals if int(e["timesteps"]) > r["steps"] / 2]
    r["late_lifts"], r["late_evals"] = sum(float(e.get("success") or 0) >= 0.5 for e in late), len(late)
    r["aen_error"] = aen_error(run_dir) if r["trained"] and algo in WITH_AEN else None
    return r


def summarize(out: Path, algos: list[str], seeds: list[int], tag: str) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """``(per algorithm, per seed)`` rows of the study in ``out``."""
    table, per_seed = [], []
    def med(v: list[float]) -> float | None:
        return statistics.median(v) if v else None

    for algo in algos:
        rows = [seed_row(out, algo, s, tag) for s in seeds]
        per_seed += [dict(r, algo=algo, label=LABELS.get(algo, algo)) for r in rows if r["trained"]]
        present = [r for r in rows if r["trained"]]

        def values(key: str, rows: list[dict[str, Any]] = present) -> list[float]:
            return [r[key] for r in rows if r.get(key) is not None]

        violations = values("final_safety_stop")
        table.append(
            dict(
                algo=algo,
                label=LABELS.get(algo, algo),
                seeds=len(seeds),
                trained=len(present),
                complete=sum(r["status"] == "complete" for r in rows),
                successes=sum(bool(r.get("success")) for r in present),
                starts_median=med(values("starts_held")),
                starts_n=max(values("starts_n"), default=None),
                holding=sum(bool(r.get("success")) and (r.get("starts_held") or 0) >= 0.9 * (r.get("starts_n") or 0)
                            for r in present),
                ever_succeeded=len(values("first_success")),
                median_first_success=med(values("first_success")),
                median_steps=med(values("steps")),
                final_return=med(values("final_return")),
                final_height=med(values("final_height")),
                best_height=med(values("best_height")),
                max_tilt=med(values("final_max_tilt")),
                violation_rate=(sum(violations) / len(violations)) if violations else None,
                late_lifts=sum(r["late_lifts"] for r in present),
                late_evals=sum(r["late_evals"] for r in present),
                gap_drift=med(values("gap_drift")),
                aen_error=med(values("aen_error")),
            )
        )
    return table, per_seed


def _f(v: Any, fmt: str = "{:.3f}") -> str:
    return "-" if v is None else fmt.format(v)


def _mm(metres: float | None) -> str:
    return "-" if metres is None else f"{1000 * metres:.1f}"


def format_seed_table(rows: list[dict[str, Any]]) -> str:
    """One line per seed: how far it got (the issue asks for that where the targets are not met)."""
    lines = [
        "| algorithm | seed | status | steps | wall time (min) | first noise-free success (steps) | "
        "training evaluations lifting, second half | best eval pot height (m) | "
        "final checkpoint lifts (nominal start) | perturbed starts lifted (ended by the safety limit) | "
        "final eval return | final pot height (m) | final max tilt (rad) | safety stop in final eval | "
        "gripper-gap drift, nominal / starts median (mm) | "
        "AEN RMS error vs true partner action, / 0.04 rad/s (last 20k steps) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        wall = r.get("wall_s")  # the run's own clock (resumed runs: the sum of their stretches)
        stop = r.get("final_safety_stop")
        lifted = "-" if r["status"] != "complete" else ("yes" if r.get("success") else "no")
        starts = "-" if r.get("starts_held") is None else f"{r['starts_held']}/{r['starts_n']}"
        if r.get("starts_stopped") is not None:
            starts += f" ({r['starts_stopped']} stopped)"
        lines.append(
            f"| {r['label']} | {r['seed']} | {r['status']} | {r['steps']} | {_f(wall and wall / 60, '{:.0f}')} | "
            f"{_f(r['first_success'], '{:d}')} | "
            f"{r['late_lifts']} of {r['late_evals']} | {_f(r['best_height'])} | {lifted} | {starts} | "
            f"{_f(r['final_return'], '{:.1f}')} | {_f(r['final_height'])} | "
            f"{_f(r['final_max_tilt'])} | {'-' if stop is None else ('yes' if stop else 'no')} | "
            f"{_mm(r.get('gap_drift'))} / {_mm(r.get('starts_gap_drift'))} | {_f(r['aen_error'], '{:.2f}')} |"
        )
    return "\n".join(lines)


def format_table(table: list[dict[str, Any]]) -> str:
    """One line per algorithm. "final" columns: the noise-free episode of each finished seed's saved checkpoint
    (:func:`checkpoint_evaluation`; an interrupted seed's last evaluation); "any noise-free success": some
    periodic evaluation succeeded, so the run's ``best/`` checkpoint lifts."""
    f = _f

    lines = [
        "| algorithm | seeds trained / planned | steps per seed (median) | successes (final checkpoint, noise-free) | "
        "perturbed starts lifted (median) | seeds holding the lift (nominal + >= 90 % of starts) | "
        "seeds with any noise-free success | median steps to first success | "
        "training evaluations lifting, second half (all seeds) | final eval return | final pot height (m) | "
        "best eval pot height (m) | max tilt (rad) | safety stop in final eval | gripper-gap drift, nominal (mm, median) | "
        "AEN RMS error / 0.04 (median) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in table:
        starts = "-" if r.get("starts_median") is None else f"{r['starts_median']:g}/{r['starts_n']}"
        lines.append(
            f"| {r['label']} | {r['trained']} / {r['seeds']} | {f(r['median_steps'], '{:.0f}')} | "
            f"{r['successes']} of {r['trained']} | {starts} | {r['holding']} | "
            f"{r['ever_succeeded']} | {f(r['median_first_success'], '{:.0f}')} | {r['late_lifts']} of {r['late_evals']} | "
            f"{f(r['final_return'], '{:.1f}')} | {f(r['final_height'])} | {f(r['best_height'])} | {f(r['max_tilt'])} | "
            f"{f(r['violation_rate'], '{:.0%}')} | {_mm(r['gap_drift'])} | {f(r['aen_error'], '{:.2f}')} |"
        )
    return "\n".join(lines)


def figure_runs(out: Path, algos: list[str], seeds: list[int], tag: str) -> list[Any]:
    """The runs the learning-curve figure shows. It averages an algorithm's seeds over their common length, so a
    seed still training would cut the curve short: each algorithm shows its complete seeds (all of them while none
    is complete, e.g. a study stopped early)."""
    runs = []
    for algo in algos:
        of_algo = []
        for s in seeds:
            try:
                of_algo.append(read_run(seed_dir(_study_dirs(out, algo, tag), algo, s), require_model=False))
            except RunError:
                pass
        runs += [run for run in of_algo if run.status == "complete"] or of_algo
    return runs


def report(args: argparse.Namespace) -> None:
    JUDGE.update(physics=args.judge_physics, starts=args.judge_starts)
    out = Path(args.out)
    seeds = parse_seeds(args.seeds)
    table, per_seed = summarize(out, args.algos, seeds, args.tag)
    text = format_table(table) + "\n\nPer seed:\n\n" + format_seed_table(per_seed)
    print(text)
    suffix = f"_{args.tag}" if args.tag else ""
    atomic_write(out / f"learning_table{suffix}.md", text + "\n")
    atomic_write(out / f"learning_table{suffix}.json", json.dumps({"algorithms": table, "seeds": per_seed}, indent=2))
    runs = figure_runs(out, args.algos, seeds, args.tag)
    if runs:
        from sb3_aen.workflows.plotting import plot_learning_curves

        try:
            plot_learning_curves(runs, out / f"learning_curves{suffix}.png", x="timesteps",
                                 title="Two-arm lift: episode return while training")
        except RunError as exc:
            print(f"no figure: {exc}", file=sys.stderr)


def violation_rates(base: Path, finetuned: Path, last: int = 5000) -> list[dict[str, Any]]:
    """The tightened-delta stage's safety record: per delta, the share of training episodes (exploration noise
    on) ended by the safety limit over the last ``last`` steps at that delta, and the noise-free evaluation at
    the end of it. The first row is the base run at its own delta (before fine-tuning)."""
    rows = []
    for run_dir, label in ((base, "before (base run)"), (finetuned, "after fine-tuning")):
        force_limits = _stage_force_limits(run_dir)
        episodes = read_csv(run_dir / "episodes.csv")
        evals = read_csv(run_dir / "evaluations.csv")
        deltas = sorted({float(e["delta"]) for e in episodes}, reverse=True)
        for delta in deltas:
            at = [e for e in episodes if float(e["delta"]) == delta]
            end = max(int(e["timesteps"]) for e in at)
            recent = [e for e in at if int(e["timesteps"]) > end - last]
            final = [e for e in evals if e.get("delta") not in (None, "") and float(e["delta"]) == delta]
            ev = final[-1] if final else {}
            rows.append(dict(
                run=label, delta=delta, steps=end, episodes=len(recent),
                violation_rate=sum(int(e["safety_stop"]) for e in recent) / len(recent),
                force_limit=force_limits.get(delta),
                force_stop_rate=(sum(int(float(e["force_stop"])) for e in recent if e.get("force_stop") not in (None, ""))
                                 / len(recent)),
                max_peak_handle_force=max((float(e["peak_handle_force"]) for e in recent
                                           if e.get("peak_handle_force") not in (None, "")), default=None),
                eval_force_stop=None if not ev or ev.get("force_stop") in (None, "") else bool(int(float(ev["force_stop"]))),
                mean_length=statistics.fmean(float(e["length"]) for e in recent),
                eval_safety_stop=None if not ev else bool(int(float(ev["safety_stop"]))),
                eval_final_height=None if not ev else float(ev["final_height"]),
                eval_max_tilt=None if not ev else float(ev["max_tilt"]),
                peak_handle_force=_mean_of(recent, "peak_handle_force"),
                eval_peak_handle_force=_float_or_none(ev.get("peak_handle_force")),
            ))
    return rows


def _stage_force_limits(run_dir: Path) -> dict[float, float | None]:
    """delta -> the handle-force limit its stage trained with (a fine-tune's ``stages``, else the run's own)."""
    manifest = json.loads((run_dir / "run.json").read_text())
    stages = manifest.get("stages") or []
    if stages:
        return {float(st["delta"]): st.get("force_limit") for st in stages}
    config = json.loads((run_dir / "config.json").read_text())
    env_kwargs = config.get("env_kwargs") or {}
    return {float(env_kwargs.get("delta", 0.02)): env_kwargs.get("force_limit")}


def _float_or_none(value: Any) -> float | None:
    return None if value in (None, "") else float(value)


def _mean_of(rows: list[dict[str, Any]], key: str) -> float | None:
    """Mean of a column over episode rows (``None`` where the column is absent: runs from before it existed)."""
    values = [float(r[key]) for r in rows if r.get(key) not in (None, "")]
    return statistics.fmean(values) if values else None


def format_violation_table(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| run | delta (m) | force limit (N) | at step | training episodes (last 5k steps) | ended by the safety limit | "
        "ended by the force limit | mean length | peak handle force, training (mean / max, N) | noise-free eval: safety "
        "stop / force stop | final pot height (m) | max tilt (rad) | eval peak handle force (N) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def yes_no(value: bool | None) -> str:
        return "-" if value is None else ("yes" if value else "no")

    for r in rows:
        limit = r.get("force_limit")
        lines.append(
            f"| {r['run']} | {r['delta']:g} | {'-' if limit is None else f'{limit:g}'} | {r['steps']} | {r['episodes']} | "
            f"{r['violation_rate']:.0%} | {r.get('force_stop_rate', 0.0):.0%} | {r['mean_length']:.0f} | "
            f"{_f(r.get('peak_handle_force'), '{:.1f}')} / {_f(r.get('max_peak_handle_force'), '{:.1f}')} | "
            f"{yes_no(r['eval_safety_stop'])} / {yes_no(r.get('eval_force_stop'))} | "
            f"{_f(r['eval_final_height'])} | {_f(r['eval_max_tilt'])} | {_f(r.get('eval_peak_handle_force'), '{:.1f}')} |"
        )
    return "\n".join(lines)


def plot_variants(runs: dict[str, Path], path: Path, smooth: int = 20) -> Path:
    """Settings side by side, one line per run: training-episode length (how long the policy with its
    exploration noise stays inside the safety limit) and the noise-free evaluations' highest pot height."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (ax_len, ax_h) = plt.subplots(1, 2, figsize=(12, 4.8))
    for label, run_dir in runs.items():
        episodes = read_csv(run_dir / "episodes.csv")
        steps = np.array([int(e["timesteps"]) for e in episodes])
        lengths = np.array([float(e["length"]) for e in episodes])
        if len(lengths) >= smooth:
            lengths = np.convolve(lengths, np.ones(smooth) / smooth, mode="valid")
            steps = steps[smooth - 1:]
        (line,) = ax_len.plot(steps / 1000, lengths, label=label, lw=1.2)
        evals = _eval_rows(run_dir)
        ax_h.plot([int(e["timesteps"]) / 1000 for e in evals], [float(e["max_height"]) for e in evals],
                  "o-", ms=3, color=line.get_color(), label=label)
    ax_len.set(xlabel="env steps (thousands)", ylabel=f"training episode length (mean of {smooth})",
               title="Staying inside the 2 cm limit (200 = whole episode)", ylim=(0, 205))
    ax_h.axhline(1.3, color="grey", ls="--", lw=1)
    ax_h.text(0, 1.31, "success height 1.3 m", color="grey", fontsize=8)
    ax_h.set(xlabel="env steps (thousands)", ylabel="highest pot height (m)", title="Noise-free evaluations")
    for ax in (ax_len, ax_h):
        ax.grid(alpha=0.3)
    # one legend under both panels: inside, it hides the curves
    fig.legend(*ax_h.get_legend_handles_labels(), loc="lower center", ncol=min(len(runs), 4), fontsize=8)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=["aen_td3", "td3", "itd3"], choices=sorted(LABELS))
    parser.add_argument("--seeds", default="0-2", help="e.g. 0-2 or 0,3,5-9")
    parser.add_argument("--jobs", type=int, default=2, help="parallel training processes (one per core; not with --ray)")
    parser.add_argument("--ray", nargs="?", const=True, default=None, metavar="ADDRESS",
                        help="each (algorithm, seed) a task on a Ray cluster (as sb3-aen seeds --ray; docs/cluster.md)")
    parser.add_argument("--ray-cpus", type=float, default=1.0, metavar="N", help="CPUs Ray reserves per seed (default 1)")
    parser.add_argument("--timesteps", type=int, default=150_000)
    parser.add_argument("--eval-freq", type=int, default=5000)
    parser.add_argument("--judge-physics", choices=("reference", "fast"), default=None,
                        help="--report judges final checkpoints on this physics (default: each run's own)")
    parser.add_argument("--judge-starts", type=int, default=0,
                        help="--report also judges final checkpoints on the perturbed starts 0..N-1 (init_noise 1.0)")
    parser.add_argument("--snapshot-freq", type=int, default=0,
                        help="keep RUN/snapshots/<steps>/ at every multiple of this many steps (a multiple of --eval-freq)")
    parser.add_argument("--out", default="runs/study")
    parser.add_argument("--resume", action="store_true", help="keep finished seeds, continue interrupted ones")
    parser.add_argument("--set", nargs="*", action="extend", default=[], metavar="KEY=VALUE", help="hyperparameter overrides")
    parser.add_argument("--tag", default="", help="folder suffix for a variant (e.g. observed)")
    parser.add_argument("--report", action="store_true", help="only write the table and figure")
    parser.add_argument("--finetune", nargs=2, metavar=("BASE_RUN", "FINETUNED_RUN"),
                        help="only report the violation rates of `sb3-aen finetune` (before / after, per delta)")
    parser.add_argument("--compare", nargs="+", metavar="LABEL=RUN",
                        help="only draw runs of different settings side by side into --figure")
    parser.add_argument("--figure", default="variants.png", help="the --compare figure (PNG)")
    args = parser.parse_args(argv)
    if args.compare:
        pairs = [item.partition("=") for item in args.compare]
        if any(not sep or not label for label, sep, _ in pairs):
            parser.error("--compare takes LABEL=RUN_FOLDER items")
        print(f"written: {plot_variants({label: Path(run) for label, _, run in pairs}, Path(args.figure))}")
        return
    if args.finetune:
        text = format_violation_table(violation_rates(Path(args.finetune[0]), Path(args.finetune[1])))
        print(text)
        atomic_write(Path(args.finetune[1]) / "violation_rates.md", text + "\n")
        return
    if not args.report:
        run_study(args)
    report(args)


if __name__ == "__main__":
    main()
