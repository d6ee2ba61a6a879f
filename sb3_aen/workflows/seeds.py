"""Several seeds of one algorithm in parallel processes, with one summary (the paper: 8 of 10 runs succeed).

Each seed is an ordinary run folder ``<out_root>/<algo>_seed<N>/`` written by :func:`train_run`; the summary
``<out_root>/seeds_<algo>.json`` is rewritten (atomically) every time a seed finishes. With ``resume=True``
complete seeds are never rerun, interrupted ones continue from their checkpoint, and broken ones restart.

Where the seeds run is the only choice made here: local processes (``jobs``), or Ray tasks on a cluster
(``ray=``, :mod:`sb3_aen.workflows.cluster`). Both run :func:`_worker` on the same arguments, so a seed's run
folder is the same wherever it was trained.
"""

from __future__ import annotations

import os
import re
import signal
import statistics
import sys
import threading
import time
import traceback
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from sb3_aen.workflows.run_checkpoints import repair_checkpoint
from sb3_aen.workflows.config import MAX_SEEDS, ConfigError, check_algo, check_backend, check_env, check_seed
from sb3_aen.workflows.io import atomic_write_json, check_not_root_or_source, read_json
from sb3_aen.workflows.holding_eval import resolve_eval_starts
from sb3_aen.workflows.locks import LOCK_NAME, holder, run_lock
from sb3_aen.workflows.runs import (
    CONFIG_JSON,
    CONFIG_YAML,
    RUN_FORMAT,
    RUN_FORMAT_VERSION,
    RUN_MANIFEST,
    RunError,
    RunInfo,
    read_run,
)

SUMMARY_FORMAT = "sb3_aen.seeds"
SUMMARY_FORMAT_VERSION = 1
# the keys every summary has had, from before it carried its format mark (issue 40): how an old one is known
_SUMMARY_KEYS = frozenset({"algo", "seeds", "n", "complete", "successes", "runs"})


def parse_seeds(text: str | Iterable[int]) -> list[int]:
    """``"0-9"`` -> 0..9, ``"0,3,5-6"`` -> [0, 3, 5, 6]; a list of ints passes through."""
    if not isinstance(text, str):
        seeds = [check_seed(int(s), "--seeds") for s in text]
    else:
        seeds = []
        for part in text.replace(" ", "").split(","):
            if not part:
                continue
            m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
            if not m:
                raise ConfigError(f"--seeds takes numbers and ranges such as 0-9 or 0,2,5-7; got {text!r}")
            lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
            if hi < lo:
                raise ConfigError(f"--seeds: empty range {part!r}")
            # counted before the list is built: 0-100000000000 used to end in a MemoryError
            if len(seeds) + hi - lo + 1 > MAX_SEEDS:
                raise ConfigError(f"--seeds {text}: more than {MAX_SEEDS} seeds; run them in batches")
            check_seed(hi, "--seeds")
            seeds.extend(range(lo, hi + 1))
    if len(seeds) > MAX_SEEDS:
        raise ConfigError(f"--seeds: {len(seeds)} seeds, more than {MAX_SEEDS}; run them in batches")
    if not seeds:
        raise ConfigError("--seeds is empty")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds lists a seed twice: {seeds}")
    return seeds


def seed_dir(out_root: str | os.PathLike, algo: str, seed: int) -> Path:
    return Path(out_root) / f"{algo}_seed{seed}"


def summary_path(out_root: str | os.PathLike, algo: str) -> Path:
    return Path(out_root) / f"seeds_{algo}.json"


def is_seeds_summary(data: Any, algo: str) -> bool:
    """``data`` (a JSON file's content) is the summary ``sb3-aen seeds`` wrote for ``algo``: it carries the summary's
    format mark, or (a summary from before the mark) has every key a summary has always had."""
    if not isinstance(data, dict) or data.get("algo") != algo:
        return False
    if "format" in data:
        return data["format"] == SUMMARY_FORMAT
    return _SUMMARY_KEYS <= set(data) and isinstance(data["runs"], list)


def _check_summary_file(path: Path, algo: str) -> None:
    """The summary is rewritten whenever a seed finishes: refuse, before anything is written, a file of that name
    that sb3-aen seeds did not write (a user's own notes are never replaced)."""
    if not (path.exists() or path.is_symlink()):
        return
    try:
        data = read_json(path) if path.is_file() else None
    except (OSError, ValueError):
        data = None
    if not is_seeds_summary(data, algo):
        raise RunError(f"{path} is not a summary written by sb3-aen seeds; it is never replaced: move it away or "
                       "choose another --out")


def foreign_reason(path: Path) -> str | None:
    """Why the existing ``path`` is not a seed folder sb3-aen wrote (``None``: it is one). Only what carries the run
    format's marks (``run.json``: ``format`` and ``format_version``) is resumed, or deleted and retrained as broken;
    an empty folder, or one cut before its manifest (``config.json`` of a run, ``config.yml``), holds nothing to lose.
    """
    if not path.is_dir():
        return "not a folder"
    manifest_file = path / RUN_MANIFEST
    if not manifest_file.is_file():
        found = {p.name for p in path.iterdir()} - {LOCK_NAME}
        if found <= {CONFIG_JSON, CONFIG_YAML} and (CONFIG_JSON not in found or _is_run_config(path / CONFIG_JSON)):
            return None
        return f"no {RUN_MANIFEST}"
    try:
        manifest = read_json(manifest_file)
    except (OSError, ValueError):
        return f"{RUN_MANIFEST} is not JSON"
    if not isinstance(manifest, dict) or manifest.get("format") != RUN_FORMAT:
        return f"its {RUN_MANIFEST} is not an sb3-aen run manifest"
    if manifest.get("format_version") != RUN_FORMAT_VERSION:
        return (f"its {RUN_MANIFEST} has run format {manifest.get('format_version')!r}, not this sb3-aen's "
                f"{RUN_FORMAT_VERSION}")
    return None


def _is_run_config(path: Path) -> bool:
    try:
        config = read_json(path)
    except (OSError, ValueError):
        return False
    return isinstance(config, dict) and {"sb3_aen_version", "hyperparams", "command"} <= set(config)


def _refuse_foreign(path: Path, reason: str) -> RunError:
    return RunError(f"{path} was not written by sb3-aen ({reason}); seeds never resumes or replaces it: move it away "
                    "or choose another --out")


def _check_owned(out_root: Path, algo: str, seeds: Sequence[int]) -> None:
    """Before anything is repaired or written: every seed folder and the summary that exist were written by sb3-aen
    (a folder another live process trains is reported busy later, not refused here)."""
    _check_summary_file(summary_path(out_root, algo), algo)
    for seed in seeds:
        path = seed_dir(out_root, algo, seed)
        if not (path.exists() or path.is_symlink()) or holder(path) is not None:
            continue
        reason = foreign_reason(path)
        if reason is not None:
            raise _refuse_foreign(path, reason)


def _run_state(path: Path, repair: bool = False) -> str:
    """``missing``, ``foreign`` (not written by sb3-aen: never touched), ``complete``, ``interrupted``, ``broken``
    or ``busy`` (another live process holds its lock).

    A run with status ``interrupted``, or ``running`` (its process was killed: SIGKILL, a lost node), counts as
    interrupted when its checkpoint is readable, so ``--resume`` continues it as ``train --resume`` would instead
    of deleting a valid checkpoint. With ``repair`` (``--resume``) a checkpoint save cut short is repaired first
    (:func:`~sb3_aen.workflows.run_checkpoints.repair_checkpoint`): a team save killed between its two renames has
    no ``team/`` until then.
    """
    if not path.exists():
        return "missing"
    if holder(path) is not None:
        return "busy"  # another live process trains it: neither resumed nor deleted from here
    if foreign_reason(path) is not None:
        return "foreign"
    try:
        run = read_run(path, require_model=False)
    except RunError:
        return "broken"
    if run.status not in ("complete", "interrupted", "running", "failed"):  # failed: resumed from its checkpoint
        return "broken"
    if repair and run.status != "complete":
        try:
            notes = repair_checkpoint(path, run.kind)
        except (RunError, OSError, ValueError, KeyError):
            return "broken"
        for note in notes:  # said, as train --resume says its repairs
            warnings.warn(f"{path}: {note}", RuntimeWarning, stacklevel=3)
    try:
        read_run(path)
    except RunError:
        return "broken"
    return "complete" if run.status == "complete" else "interrupted"


def _worker(kwargs: dict[str, Any], mode: str) -> dict[str, Any]:
    # One seed in its own process: one torch thread, so that --jobs K uses K cores.
    import torch  # heavy: torch, only in the worker process

    torch.set_num_threads(1)
    from sb3_aen.workflows.training import remove_partial, resume_run, train_run  # heavy: torch/SB3, worker only

    out = Path(kwargs["out_dir"])
    _TRAINING.set()
    try:
        with run_lock(out):  # held before a restart deletes the folder: never delete a run another process trains
            if mode == "resume":
                resume_run(out, eval_freq=kwargs["eval_freq"], eval_episodes=kwargs["eval_episodes"])
            else:
                if mode == "restart":
                    reason = foreign_reason(out) if out.exists() else None
                    if reason is not None:  # checked again: a queued seed starts long after the plan was made
                        raise _refuse_foreign(out, reason)
                    remove_partial(out)
                train_run(**kwargs)
        return {"seed": kwargs["seed"], "ok": True}
    except KeyboardInterrupt:
        return {"seed": kwargs["seed"], "ok": False, "error": "interrupted"}
    except Exception as exc:  # reported in the summary; the other seeds go on
        return {
            "seed": kwargs["seed"],
            "ok": False,
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(),
        }
    finally:
        _TRAINING.clear()


#: Set while this worker process trains a seed (read by the parent watch).
_TRAINING = threading.Event()


def _watch_parent(parent_pid: int, poll_s: float = 0.5) -> None:
    """Pool initializer: a worker dies with its driver instead of training, then idling, forever.

    When the driver is gone (SIGKILL, a closed terminal) the worker is re-parented; the watch then sends the
    worker one SIGTERM, the stop training already handles (a resumable checkpoint at the next step boundary), and
    exits the process once no seed is training. Polling ``getppid`` needs no pipe the driver must keep open.
    """

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(poll_s)
        if _TRAINING.is_set():
            os.kill(os.getpid(), signal.SIGTERM)
            while _TRAINING.is_set():
                time.sleep(poll_s)
        os._exit(3)

    threading.Thread(target=watch, name="sb3-aen-parent-watch", daemon=True).start()


def seed_result(path: Path, seed: int) -> dict[str, Any]:
    """One seed's line of the summary, read from its run folder."""
    state = _run_state(path)
    row: dict[str, Any] = {"seed": seed, "run": str(path), "status": state}
    if state in ("complete", "interrupted"):
        row.update(run_summary(read_run(path, require_model=False)))
    return row


def run_summary(run: RunInfo) -> dict[str, Any]:
    """What a seed's summary line takes from its run's manifest (its weights are not needed)."""
    final = run.manifest.get("final_evaluation") or {}
    rate = final.get("success") if final else None
    return dict(
        num_timesteps=run.num_timesteps,
        # a seed succeeds when its final noise-free evaluation does (success rate >= 0.5 over its episodes)
        success=None if rate is None else bool(float(rate) >= 0.5),
        success_rate=rate,
        final_height=final.get("final_height"),
        max_tilt=final.get("max_tilt"),
        first_success_timesteps=run.manifest.get("first_success_timesteps"),
        wall_s=run.manifest.get("wall_s"),
    )


def summarize_seeds(rows: Sequence[Mapping[str, Any]], algo: str) -> dict[str, Any]:
    done = [r for r in rows if r.get("status") == "complete"]
    successes = [r for r in done if r.get("success")]
    firsts = [int(r["first_success_timesteps"]) for r in rows if r.get("first_success_timesteps") is not None]
    return {
        "format": SUMMARY_FORMAT,
        "format_version": SUMMARY_FORMAT_VERSION,
        "algo": algo,
        "seeds": [r["seed"] for r in rows],
        "n": len(rows),
        "complete": len(done),
        "successes": len(successes),
        "success_rate": len(successes) / len(rows) if rows else None,
        "median_first_success_timesteps": statistics.median(firsts) if firsts else None,
        "runs": list(rows),
    }


def run_seeds(
    algo: str,
    seeds: Sequence[int] | str,
    out_root: str | os.PathLike,
    *,
    jobs: int = 1,
    timesteps: int | None = None,
    resume: bool = False,
    backend: str = "mujoco",
    env: str = "two_arm_lift",
    env_kwargs: Mapping[str, Any] | None = None,
    model_kwargs: Mapping[str, Any] | None = None,
    hyperparams: str | os.PathLike | None = None,
    overrides: Mapping[str, Any] | Iterable[str] | None = None,
    eval_freq: int = 5000,
    eval_episodes: int = 1,
    verbose: int = 1,
    snapshot_freq: int = 0,
    eval_starts: int | None = None,
    ray: bool | str | None = None,
    ray_cpus: float = 1.0,
) -> dict[str, Any]:
    """Train ``algo`` for every seed, ``jobs`` processes at a time (or as Ray tasks); returns (and writes) the summary.

    :param seeds: seeds, or a string such as ``"0-9"``.
    :param out_root: parent folder of the seed runs (``<algo>_seed<N>``) and of ``seeds_<algo>.json``.
    :param jobs: parallel processes (each uses one torch thread); not used with ``ray``.
    :param resume: skip complete seeds, continue interrupted ones, restart broken ones. Without it an
        existing seed folder is an error (nothing is overwritten).
    :param ray: run each seed as a task on a Ray cluster instead of a local process: ``True`` for Ray's own
        choice of cluster (``RAY_ADDRESS``, else the one ``ray start`` runs on this machine, else a new local one),
        or its address (``"head:6379"``, ``"auto"``, ``"local"``); an already connected driver
        (``ray.init()`` called before) is used as it is. ``out_root`` must be a folder every node sees at the
        same path. Needs the ``cluster`` extra; see :mod:`sb3_aen.workflows.cluster`.
    :param ray_cpus: CPUs Ray reserves for each seed's task (each still trains with one torch thread).
    :return: ``{"n", "successes", "success_rate", "median_first_success_timesteps", "runs": [...]}``.
    Other parameters as in :func:`~sb3_aen.workflows.train_run`.
    """
    algo, env, backend = check_algo(algo), check_env(env), check_backend(backend)
    seeds = parse_seeds(seeds)
    if jobs < 1:
        raise ConfigError(f"--jobs must be >= 1, got {jobs}")
    use_ray = ray is not None and ray is not False
    if use_ray:
        from sb3_aen.workflows import cluster  # cycle: cluster imports this module (its Ray tasks run _worker)

        cluster.check_ray_cpus(ray_cpus)
        cluster.import_ray()  # a missing extra fails here, before anything is written
    out_root = Path(out_root)
    check_not_root_or_source(out_root, "--out", "seed runs")
    # Validate the config once, here, so that bad input fails before any process starts.
    from sb3_aen.workflows.training import resolve_run_config  # heavy: torch/SB3; importing seeds stays light

    cfg = resolve_run_config(algo, env, hyperparams, overrides, env_kwargs)
    eval_starts = resolve_eval_starts(eval_starts, env, backend)
    _check_owned(out_root, algo, seeds)
    plan: dict[int, str] = {}
    for seed in seeds:
        state = _run_state(seed_dir(out_root, algo, seed), repair=resume)
        if state == "missing":
            plan[seed] = "train"
        elif state == "foreign":  # became one since _check_owned looked (its trainer let go of it)
            path = seed_dir(out_root, algo, seed)
            raise _refuse_foreign(path, foreign_reason(path) or "not a run folder")
        elif not resume:
            raise RunError(
                f"{seed_dir(out_root, algo, seed)} already exists; pass --resume to keep finished seeds and run the rest"
            )
        elif state == "complete":
            continue
        elif state == "busy":
            plan[seed] = "busy"
        else:
            plan[seed] = "resume" if state == "interrupted" else "restart"
    common = dict(  # train_run's arguments shared by every seed
        timesteps=timesteps,
        backend=backend,
        env_kwargs=dict(env_kwargs or {}),
        model_kwargs=dict(model_kwargs or {}),
        env=env,
        hyperparams=str(hyperparams) if hyperparams else None,
        overrides=dict(overrides) if isinstance(overrides, Mapping) else list(overrides or []),
        eval_freq=eval_freq,
        eval_episodes=eval_episodes,
        snapshot_freq=snapshot_freq,
        eval_starts=eval_starts,
    )
    run: dict[str, Any] = dict(jobs=jobs, use_ray=use_ray, ray_cpus=ray_cpus, total_timesteps=timesteps or cfg.timesteps,
                               verbose=verbose)
    if not (use_ray and plan):
        return _run_plan(algo, seeds, plan, out_root, common, **run)
    # connect before anything is written: a wrong address is bad input like any other
    with cluster.ray_session(None if ray is True else str(ray)):
        return _run_plan(algo, seeds, plan, out_root, common, **run)


def _run_plan(  # noqa: C901 - run, report each seed, summarize
    algo: str,
    seeds: Sequence[int],
    plan: Mapping[int, str],
    out_root: Path,
    common: Mapping[str, Any],
    *,
    jobs: int,
    use_ray: bool,
    ray_cpus: float,
    total_timesteps: int | None,
    verbose: int,
) -> dict[str, Any]:
    """Run the planned seeds (``{seed: "train" | "resume" | "restart"}``) and keep ``seeds_<algo>.json`` current."""
    out_root.mkdir(parents=True, exist_ok=True)
    summary_file = summary_path(out_root, algo)
    errors: dict[int, str] = {}

    def write_summary() -> dict[str, Any]:
        rows = [seed_result(seed_dir(out_root, algo, s), s) for s in seeds]
        for r in rows:
            if r["seed"] in errors:
                r["error"] = errors[r["seed"]]
        summary = summarize_seeds(rows, algo)
        atomic_write_json(summary_file, summary)
        return summary

    def finished(seed: int, result: Mapping[str, Any]) -> None:
        if not result["ok"]:
            errors[seed] = result["error"]
            if verbose:
                print(f"seed {seed}: failed: {result['error']}", file=sys.stderr)
        summary = write_summary()
        if verbose:
            row = next(r for r in summary["runs"] if r["seed"] == seed)
            first = row.get("first_success_timesteps")
            print(
                f"seed {seed}: {row['status']}, final checkpoint "
                f"{'-' if row.get('success') is None else ('lifts' if row['success'] else 'does not lift')}, "
                + (f"first noise-free success at {first} steps" if first else "no noise-free success")
            )

    for seed in [s for s, mode in plan.items() if mode == "busy"]:
        path = seed_dir(out_root, algo, seed)
        errors[seed] = f"{path} is being trained by {holder(path) or 'another process'}: not run here"
        if verbose:
            print(f"seed {seed}: {errors[seed]}", file=sys.stderr)
    plan = {s: mode for s, mode in plan.items() if mode != "busy"}
    if verbose and len(plan) + len(errors) < len(seeds):
        print(f"seeds: {len(seeds) - len(plan) - len(errors)} already complete, running {sorted(plan)}")
    tasks = {seed: dict(algo=algo, seed=seed, out_dir=str(seed_dir(out_root, algo, seed)), **common) for seed in plan}
    if tasks and use_ray:
        from sb3_aen.workflows import cluster  # cycle: cluster imports this module (its Ray tasks run _worker)

        cluster.run_seed_tasks(
            algo, tasks, plan, finished, write_summary, num_cpus=ray_cpus, total_timesteps=total_timesteps, verbose=verbose
        )
    elif tasks:
        _run_local(tasks, plan, jobs, finished, write_summary)
    return write_summary()


def _run_local(
    tasks: Mapping[int, dict[str, Any]],
    plan: Mapping[int, str],
    jobs: int,
    finished: Callable[[int, Mapping[str, Any]], None],
    write_summary: Callable[[], Any],
) -> None:
    """Each seed in its own (spawned) process, ``jobs`` at a time; ``finished(seed, result)`` as each one ends.

    A seed is handed to the pool only when a worker is free (the pool would otherwise queue the next ones where a
    cancel cannot reach them), and none after a stop: Ctrl-C (or a seed ended by a signal) checkpoints the seeds
    that run and starts no other. Workers watch their driver and stop with it (:func:`_watch_parent`).
    """
    queue = list(tasks)
    workers = min(jobs, len(tasks))
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=_watch_parent,
                             initargs=(os.getpid(),)) as pool:
        pending: dict[Any, int] = {}
        stopped = False

        def refill() -> None:
            while queue and not stopped and len(pending) < workers:
                seed = queue.pop(0)
                pending[pool.submit(_worker, tasks[seed], plan[seed])] = seed

        refill()
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    result = fut.result()
                    stopped = stopped or result.get("error") == "interrupted"  # a signal reached the workers
                    finished(pending.pop(fut), result)
                refill()
        except KeyboardInterrupt:
            queue.clear()
            pool.shutdown(wait=True, cancel_futures=True)
            write_summary()
            raise


def format_seeds_table(summary: Mapping[str, Any]) -> str:
    lines = [f"{'seed':>4}  {'status':<11}  {'steps':>8}  {'success':<7}  {'final h (m)':>11}  {'1st success':>11}"]
    for r in summary["runs"]:
        fh = r.get("final_height")
        lines.append(
            f"{r['seed']:>4}  {r['status']:<11}  {r.get('num_timesteps', '-')!s:>8}  {r.get('success', '-')!s:<7}  "
            f"{'-' if fh is None else f'{fh:.3f}':>11}  {r.get('first_success_timesteps') or '-'!s:>11}"
        )
    med = summary.get("median_first_success_timesteps")
    lines.append(
        f"{summary['algo']}: {summary['successes']} of {summary['n']} seeds' final checkpoints succeed "
        f"(noise-free evaluation); median steps to first noise-free success: {'none yet' if med is None else int(med)}"
    )
    return "\n".join(lines)
