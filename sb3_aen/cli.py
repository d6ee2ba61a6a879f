"""The ``sb3-aen`` command: train, fine-tune, evaluate, plot, record, run seeds, share, export, deploy, demo.

A typical session (see ``docs/cli.md``)::

    sb3-aen train --algo aen_td3 --seed 0 --timesteps 150000 --out runs/aen_td3_s0
    sb3-aen finetune runs/aen_td3_s0 --delta 0.015 0.01 --timesteps 200000
    sb3-aen evaluate runs/aen_td3_s0_ft0.015-0.01
    sb3-aen plot runs/aen_td3_s* --out figures
    sb3-aen export runs/aen_td3_s0_ft0.015-0.01 --out export/aen_td3
    sb3-aen deploy export/aen_td3 --sim

Every subcommand is a thin layer over :mod:`sb3_aen.workflows`. Bad input prints one ``error:`` line on
stderr and exits with status 2; Ctrl-C while training saves a resumable checkpoint and exits with 130.

Subcommand imports are lazy (inside the handlers) to keep ``sb3-aen --help`` fast: torch, SB3 and MuJoCo load
only for the command that needs them.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from sb3_aen import pretrained

__all__ = ["build_parser", "main"]

PROG = "sb3-aen"
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (``sb3-aen train: error: ...``), exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _fail(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _run_or_scripted(text: str) -> str:
    """``--policy`` of record: ``scripted`` stays, ``pretrained:NAME`` becomes its folder, a path stays a path."""
    from sb3_aen.pretrained import run_argument

    return text if text == "scripted" else run_argument(text)


def _positive_int(text: str) -> int:
    try:
        value = int(float(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1 or float(text) != value:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _nonnegative_int(text: str) -> int:
    try:
        value = int(float(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}") from None
    if value < 0 or float(text) != value:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}")
    return value


def _positive_finite(text: str, what: str) -> float:
    """``text`` as a finite number > 0, or argparse's error naming ``what`` (e.g. "delta must be a number of metres")."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} > 0, got {text!r}") from None
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"{what} > 0, got {text!r}")
    return value


def _newtons(text: str) -> float:
    return _positive_finite(text, "a force limit must be a number of newtons")


def _delta(text: str) -> float:
    return _positive_finite(text, "delta must be a number of metres")


# -- handlers ----------------------------------------------------------------------------------------------------
def _set_torch_threads(n: int) -> None:
    import torch

    torch.set_num_threads(n)


def _train(args: argparse.Namespace) -> int:
    from sb3_aen.workflows.training import resume_run, train_run

    _set_torch_threads(args.torch_threads)
    if args.demo_episodes and not args.demos:
        return _fail("--demo-episodes needs --demos")
    if args.resume and args.demos:  # the checkpoint's replay buffers already hold them
        return _fail("--demos cannot be given on --resume: the run's replay buffers were pre-filled when it started")
    if args.demos:
        demos = args.demos if not os.path.exists(args.demos) else os.path.abspath(args.demos)
        keep_warmup = any(item.startswith("warmup_policy=") for item in args.set)
        args.set = [*([] if keep_warmup else ["warmup_policy=none"]), *args.set, f"demos={demos}",
                    *([f"demo_episodes={args.demo_episodes}"] if args.demo_episodes else [])]
    if args.resume and args.eval_starts is not None:  # its best/ so far was chosen on the run's own starts
        return _fail("--eval-starts cannot change on --resume: the run keeps the perturbed starts it began with")
    if args.resume:
        # what a resume cannot change is refused by name, not ignored (the options below default to None)
        fixed = {"algo": args.algo, "backend": args.backend, "env": args.env, "seed": args.seed, "n_envs": args.n_envs,
                 "hyperparams": args.hyperparams, "out": args.out}
        path = resume_run(
            args.resume, progress_bar=args.progress_bar, eval_freq=args.eval_freq, eval_episodes=args.eval_episodes,
            timesteps=args.timesteps, fixed=fixed, overrides=args.set,
        )
    else:
        if not args.algo:
            from sb3_aen.registry import ALGORITHMS

            return _fail(f"train needs --algo ({', '.join(ALGORITHMS)}), or --resume RUN")
        seed = 0 if args.seed is None else args.seed
        out = args.out or os.path.join("runs", f"{args.algo}_seed{seed}")
        path = train_run(
            args.algo,
            seed,
            args.timesteps,
            out,
            backend=args.backend or "mujoco",
            env=args.env or "two_arm_lift",
            n_envs=args.n_envs,
            hyperparams=args.hyperparams,
            overrides=args.set,
            eval_freq=5000 if args.eval_freq is None else args.eval_freq,
            eval_episodes=args.eval_episodes or 1,
            eval_starts=args.eval_starts,
            progress_bar=args.progress_bar,
            overwrite=args.overwrite,
            verbose=args.verbose,
        )
    _print_run(path)
    return 0


def _print_run(path: Path) -> None:
    from sb3_aen.workflows.runs import read_run

    run = read_run(path)
    final = run.manifest.get("final_evaluation") or {}
    height = final.get("final_height")
    first = run.manifest.get("first_success_timesteps")
    wall = run.manifest.get("wall_s")
    success = final.get("success")
    print(
        f"run {path}: {run.algo}, {run.num_timesteps} steps in {'?' if wall is None else f'{float(wall):.0f}'} s; "
        f"noise-free evaluation: {'-' if success is None else ('lifts' if success >= 0.5 else 'does not lift')}, "
        f"final height {'-' if height is None else f'{height:.3f} m'}; "
        + (f"first noise-free success at {first} steps" if first else "no noise-free success yet")
    )


def _finetune(args: argparse.Namespace) -> int:
    from sb3_aen.workflows.training import finetune_run

    _set_torch_threads(args.torch_threads)
    path = finetune_run(
        args.run,
        deltas=args.delta,
        timesteps=args.timesteps,
        out_dir=args.out,
        refill_steps=args.refill_steps,
        noise=args.noise,
        eval_freq=5000 if args.eval_freq is None else args.eval_freq,
        eval_episodes=args.eval_episodes or 1,
        eval_starts=args.eval_starts,
        progress_bar=args.progress_bar,
        overwrite=args.overwrite,
        verbose=args.verbose,
        force_limits=args.force_limit,
    )
    from sb3_aen.workflows.runs import read_run

    for stage in read_run(path).manifest.get("stages", []):
        ev = stage.get("evaluation") or {}
        limit = f", force limit {stage['force_limit']:g} N" if stage.get("force_limit") is not None else ""
        if not ev:
            print(f"  delta {stage['delta']:g} m{limit} to step {stage['num_timesteps']}: no evaluation")
            continue
        lifts = "lifts" if float(ev.get("success") or 0) >= 0.5 else "does not lift"
        stop = "stopped by the safety limit" if float(ev.get("safety_stop") or 0) >= 0.5 else "no safety stop"
        if float(ev.get("force_stop") or 0) >= 0.5:
            stop = "stopped by the force limit"
        height = ev.get("final_height")
        print(
            f"  delta {stage['delta']:g} m{limit} to step {stage['num_timesteps']}: noise-free evaluation {lifts}, "
            f"final height {'-' if height is None else f'{float(height):.3f} m'}, {stop}"
        )
    _print_run(path)
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from sb3_aen.workflows.config import ConfigError, load_hyperparams, parse_overrides
    from sb3_aen.workflows.evaluation import check_evaluation_record, evaluate_checkpoint, evaluate_run, format_table
    from sb3_aen.workflows.io import atomic_write_json
    from sb3_aen.workflows.runs import RUN_MANIFEST

    overrides = parse_overrides(args.set)
    if args.json:
        from sb3_aen.workflows.io import check_output_file, is_evaluation_json

        check_output_file(args.json, args.overwrite, (".json",), "evaluation JSON", is_evaluation_json)
    judge = dict(episodes=args.episodes, backend=args.backend, delta=args.delta, env_overrides=overrides,
                 physics=args.physics, starts=args.starts, first_start=args.first_start)

    def is_bare(p: Path) -> bool:
        return p.suffix == ".zip" or ((p / "manifest.json").is_file() and not (p / RUN_MANIFEST).is_file())

    # every run's own record checked before the first evaluation: a refusal leaves no run half-done
    # a shipped team inside the installed package is read-only: its table is printed, no record written there
    read_only = [t for t in args.runs if pretrained.is_pretrained(t)]
    records = {} if args.json else {
        target: check_evaluation_record(target, overwrite=args.overwrite, **judge)
        for target in args.runs if target not in read_only and not is_bare(Path(target))
    }
    rows, written = [], []
    for target in args.runs:
        p = Path(target)
        if not is_bare(p):  # a run folder (read_run names what is wrong with it otherwise)
            result = evaluate_run(p, out="" if args.json or target in read_only else None, overwrite=args.overwrite,
                                  **judge)
            if target in records:
                written.append(str(records[target]))
        else:  # a bare checkpoint: the env comes from the hyperparameter file's env_kwargs
            if args.starts or args.physics or args.first_start:
                raise ConfigError(f"{p}: --starts and --physics need a run folder (sb3-aen train / share output)")
            kwargs = {**load_hyperparams("td3" if p.suffix == ".zip" else "aen_td3", args.env).env_kwargs, **overrides}
            if args.delta is not None:
                kwargs["delta"] = args.delta
            result = evaluate_checkpoint(
                p, episodes=args.episodes, env=args.env, backend=args.backend or "mujoco", env_kwargs=kwargs
            )
        rows.append(result)
    print(format_table(rows))
    if args.json:
        atomic_write_json(args.json, {"evaluations": rows} if len(rows) > 1 else rows[0])
        written = [args.json]
    _say_written(written, [] if args.json else read_only)
    return 0


def _say_written(written: Sequence[str], read_only: Sequence[str]) -> None:
    if written:
        print(f"written: {', '.join(written)}")
    if read_only:
        print(f"not written (a shipped team inside the installed package is read-only; --json FILE writes the record "
              f"where you say): {', '.join(read_only)}")


def _plot(args: argparse.Namespace) -> int:
    from sb3_aen.workflows.plotting import plot_runs
    from sb3_aen.workflows.config import ConfigError
    from sb3_aen.workflows.runs import RUN_MANIFEST
    from sb3_aen.workflows.tensorboard_plots import is_tensorboard_folder, plot_tensorboard

    logs = [r for r in args.runs if is_tensorboard_folder(r)]
    for r in args.runs:
        if Path(r).is_dir() and r not in logs and not (Path(r) / RUN_MANIFEST).is_file():
            raise ConfigError(f"{r}: neither a run folder (run.json) nor a folder of TensorBoard logs "
                              "(events.out.tfevents.* files): give a run folder, or the tensorboard_log of a team or model")
    if logs and len(logs) < len(args.runs):
        raise ConfigError(f"plot takes run folders or TensorBoard log folders, not both in one figure: {', '.join(logs)} "
                          "hold TensorBoard logs only")
    if logs:  # a team or model trained in Python (make_team / Coordinator with tensorboard_log=...)
        written = plot_tensorboard(logs, args.out, tags=args.tags, smooth=args.smooth or 1, overwrite=args.overwrite)
    else:
        if args.tags:
            raise ConfigError("--tags picks TensorBoard scalars; run folders are plotted from their CSV logs")
        written = plot_runs(args.runs, args.out, x=args.x, smooth=20 if args.smooth is None else args.smooth,
                            trajectories=not args.no_trajectories, scripted=args.scripted, overwrite=args.overwrite)
    for path in written:
        print(f"written: {path}")
    return 0


def _video(args: argparse.Namespace) -> int:
    from sb3_aen.workflows.video import record_run_video

    from sb3_aen.workflows.io import check_output_file, is_video_file

    check_output_file(args.out, args.overwrite, (".gif", ".mp4"), "video", is_video_file)
    info = record_run_video(
        args.run,
        args.out,
        backend=args.backend,
        delta=args.delta,
        width=args.width,
        height=args.height,
        camera=args.camera,
        max_steps=args.max_steps,
        frame_every=args.frame_every,
    )
    print(
        f"written: {info['path']} ({info['frames']} frames; final pot height {info.get('pot_height', float('nan')):.3f} m, "
        f"success {info.get('is_success')})"
    )
    return 0


def _seeds(args: argparse.Namespace) -> int:
    from sb3_aen.workflows.seeds import format_seeds_table, run_seeds

    if args.ray is not None and args.jobs != 1:
        return _fail("--jobs is for local processes; with --ray the cluster runs as many seeds at once as its CPUs "
                     "allow (--ray-cpus each)")
    summary = run_seeds(
        args.algo,
        args.seeds,
        args.out,
        jobs=args.jobs,
        ray=args.ray,
        ray_cpus=args.ray_cpus,
        timesteps=args.timesteps,
        resume=args.resume,
        backend=args.backend,
        env=args.env,
        hyperparams=args.hyperparams,
        overrides=args.set,
        eval_freq=5000 if args.eval_freq is None else args.eval_freq,
        eval_episodes=args.eval_episodes or 1,
        eval_starts=args.eval_starts,
    )
    print(format_seeds_table(summary))
    print(f"written: {Path(args.out) / ('seeds_' + summary['algo'] + '.json')}")
    failed = any(r.get("error") for r in summary["runs"])  # e.g. a seed another process was training
    return 0 if summary["complete"] == summary["n"] and not failed else 1


def _share(args: argparse.Namespace) -> int:
    from sb3_aen.workflows.share import share_run

    out = share_run(args.run, args.out, overwrite=args.overwrite, policy_only=args.policy_only)
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    print(f"written: {out} ({size / 1e6:.1f} MB; no replay buffers, no machine paths)")
    return 0


def _record(args: argparse.Namespace) -> int:
    from sb3_aen.workflows.demos import record_command

    record_command(args.out, args.policy, args.episodes, seed=args.seed, noise_std=args.noise_std, algo=args.algo,
                   env=args.env, backend=args.backend, overrides=args.set, overwrite=args.overwrite,
                   progress_bar=args.progress_bar)
    return 0


def _demo(args: argparse.Namespace) -> int:
    from sb3_aen.demo import run_demo

    report = run_demo(args.out, quick=args.quick, overwrite=args.overwrite)
    print(f"demo finished in {report['wall_s']:.0f} s; everything is in {args.out} (start with {args.out}/README.md)")
    return 0


# -- the parser --------------------------------------------------------------------------------------------------------
def _eval_starts_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--eval-starts",
        type=_nonnegative_int,
        default=None,
        metavar="K",
        help="each evaluation also runs K perturbed starts of a bank of their own (never a training start), and best/ "
             "is the evaluation that held the most (default: 5 for the two-arm lift on the mujoco backend, else 0; "
             "--resume: the run's own)",
    )


def _training_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--eval-freq",
        type=int,
        default=None,
        metavar="STEPS",
        help="noise-free evaluation every STEPS steps, logged to evaluations.csv/json (default 5000; --resume: the "
             "run's own)",
    )
    p.add_argument(
        "--eval-episodes",
        type=_positive_int,
        default=None,
        help="episodes per evaluation (default 1: the two-arm lift is deterministic; --resume: the run's own)",
    )
    _eval_starts_option(p)
    p.add_argument("--no-progress-bar", dest="progress_bar", action="store_false", help="no progress bar")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run folder (once the new run completes)")
    p.add_argument("-v", "--verbose", type=int, default=0, help="SB3 verbosity (0, 1, 2)")
    # Measured: a fine-tune with torch's default 2 threads next to two 1-thread runs took a whole core for
    # 5 env steps/s while the others made 13 each; the nets are small, the physics wants the cores.
    p.add_argument(
        "--torch-threads",
        type=_positive_int,
        default=1,
        metavar="N",
        help="torch intra-op threads (default 1: the nets are small, MuJoCo needs the cores; "
        "more threads fight when several runs share a machine)",
    )


def build_parser() -> argparse.ArgumentParser:
    from sb3_aen.workflows.config import ALGOS, BACKENDS, ENVS

    parser = _Parser(
        prog=PROG,
        description="AEN-TD3 for Stable-Baselines3: train the two-arm lift (centralized TD3 or a decentralized AEN-TD3 "
        "team), fine-tune under tighter safety limits, evaluate, plot, export and deploy. Start with `sb3-aen demo "
        "--out demo_out` (a few minutes), then `sb3-aen train --help`.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="workflow:\n"
        "  sb3-aen train --algo aen_td3 --seed 0 --out runs/aen_td3_s0      # train (run folder)\n"
        "  sb3-aen finetune runs/aen_td3_s0 --delta 0.015 0.01              # tighter safety limit\n"
        "  sb3-aen evaluate runs/aen_td3_s0_ft0.015-0.01                    # noise-free table + JSON\n"
        "  sb3-aen plot runs/* --out figures                                # learning curves, heights\n"
        "  sb3-aen seeds --algo td3 --seeds 0-9 --jobs 2 --out runs/td3     # N seeds, one summary\n"
        "  sb3-aen export RUN --out export/ && sb3-aen deploy export/ --sim  # 20 Hz controller replay",
    )
    from sb3_aen.version import __version__

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    algos, backends, envs = list(ALGOS), list(BACKENDS), list(ENVS)

    p = sub.add_parser(
        "train",
        help="train one run (writes a run folder)",
        description="Train a run and write its folder: the checkpoint (model.zip for td3, team/ for a team), "
        "run.json, the resolved config (config.json, config.yml), episodes.csv, evaluations.csv/json "
        "(periodic noise-free evaluations) and TensorBoard logs (tb/). Hyperparameters come from "
        "sb3_aen/presets/<algo>.yml (rl-zoo3 format); --set overrides single keys.",
    )
    p.add_argument(
        "--algo",
        choices=algos,
        help="; ".join(
            f"{name}: {spec['label']} "
            + ("team (one model per arm)" if spec["kind"] == "team" else "on the joint view")
            for name, spec in ALGOS.items()
        ),
    )
    p.add_argument("--seed", type=int, default=None, help="random seed (default 0)")
    p.add_argument("--timesteps", type=_positive_int, default=None,
                   help="env steps (default: n_timesteps of the file; --resume: a new total for the run)")
    p.add_argument("--backend", choices=backends, default=None, help="mujoco (fast, default) or robosuite (the reference)")
    p.add_argument(
        "--env", choices=envs, default=None, help="two_arm_lift (default) or cooperative (the fast bar-lift)"
    )
    p.add_argument("--n-envs", type=_positive_int, default=None, help="parallel envs in subprocesses (td3 only)")
    p.add_argument("--out", help="run folder (default runs/<algo>_seed<N>)")
    p.add_argument("--hyperparams", metavar="FILE", help="rl-zoo3 hyperparameter file (default sb3_aen/presets/<algo>.yml)")
    p.add_argument(
        "--set",
        nargs="+",
        action="extend",
        metavar="KEY=VALUE",
        default=[],
        help="override hyperparameters, e.g. --set learning_rate=3e-4 env_kwargs.horizon=100",
    )
    p.add_argument("--resume", metavar="RUN", help="continue an interrupted run folder instead of starting one")
    p.add_argument("--demos", metavar="DATASET",
                   help="pre-fill every replay buffer with recorded episodes (a folder written by `sb3-aen record`, "
                        "or a Minari dataset id) instead of the preset's scripted warm-up (--set warmup_policy=scripted "
                        "keeps both)")
    p.add_argument("--demo-episodes", type=_positive_int, metavar="N", help="use only the first N episodes of --demos")
    _training_options(p)
    p.set_defaults(func=_train)

    p = sub.add_parser(
        "finetune",
        help="continue a trained run under tighter safety limits (delta schedule)",
        description="The tightened-delta stage of the paper: continue RUN's checkpoint for --timesteps steps "
        "at each --delta in turn (default 0.015 then 0.01 m, 200000 steps each), changing delta on the live "
        "env. Writes a new run folder (default RUN_ft<deltas>) with each stage's checkpoint under stages/ "
        "(a run folder at that stage's limits: evaluate, export and share take it).",
    )
    p.add_argument("run", type=pretrained.run_argument,
                   help="a run folder written by `sb3-aen train`"
                   " (or pretrained:aen_td3 / pretrained:td3)")
    p.add_argument(
        "--delta",
        type=_delta,
        nargs="+",
        default=[0.015, 0.01],
        metavar="METRES",
        help="safety limits |d_t - d_0| <= delta, one stage each (default 0.015 0.01)",
    )
    p.add_argument("--timesteps", type=_positive_int, default=200_000, help="steps per stage (default 200000)")
    p.add_argument("--out", help="new run folder (default <run>_ft<deltas>)")
    p.add_argument(
        "--refill-steps",
        type=_nonnegative_int,
        default=None,
        help="steps collected with the trained policy before gradient steps resume (default: learning_starts)",
    )
    p.add_argument(
        "--noise",
        choices=("scaled", "fixed"),
        default="scaled",
        help="exploration noise per stage: 'scaled' with delta / the run's delta (default), or 'fixed' (the run's)",
    )
    p.add_argument(
        "--force-limit",
        type=_newtons,
        nargs="+",
        default=None,
        metavar="NEWTONS",
        help="handle-force limit per stage (one for all, or one per --delta): an episode ends when a gripper's force "
        "on its handle exceeds it (default: the run's; none in the paper's task)",
    )
    _training_options(p)
    p.set_defaults(func=_finetune)

    p = sub.add_parser(
        "share",
        help="copy a run folder for sharing: models, config and logs; no replay buffers or machine paths",
        description="Write a copy of RUN that can go into a repository or to a colleague: the models, the "
        "config and the training logs, without the replay buffers of the resumable checkpoint, with this "
        "machine's paths made relative (see sb3_aen.workflows.share). The copy evaluates, exports and "
        "fine-tunes like the original.",
    )
    p.add_argument("run", metavar="RUN", type=pretrained.run_argument,
                   help="a run folder written by `sb3-aen train` or `finetune`"
                   " (or pretrained:aen_td3 / pretrained:td3)")
    p.add_argument("--out", required=True, help="the copy's folder")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out (once the copy is complete)")
    p.add_argument("--policy-only", action="store_true",
                   help="only the final checkpoint, its optimizers' states emptied: no best/, snapshots, stages or "
                        "TensorBoard logs (what a results page or a wheel ships; a fine-tune starts fresh optimizers)")
    p.set_defaults(func=_share)

    p = sub.add_parser(
        "evaluate",
        help="noise-free evaluation of checkpoints: table + JSON",
        description="Deterministic episodes of each run's checkpoint (a run folder, a team folder or a td3 "
        "zip) on the env rebuilt from the run's config. Prints success rate, final height, max tilt and "
        "safety violations; writes RUN/evaluation.json (or --json).",
    )
    p.add_argument("runs", nargs="+", metavar="RUN", type=pretrained.run_argument,
                   help="run folder(s), team folder(s) or .zip checkpoint(s)"
                   " (or pretrained:aen_td3 / pretrained:td3)")
    p.add_argument(
        "--episodes", type=_positive_int, default=1, help="episodes per checkpoint (default 1; the task is deterministic)"
    )
    p.add_argument("--backend", choices=backends, default=None, help="evaluate on this backend (default: the run's)")
    p.add_argument("--delta", type=_delta, default=None, help="evaluate under this safety limit (m; default: the run's)")
    p.add_argument("--physics", choices=("reference", "fast"), default=None,
                   help="judge on this physics (default: the run's; 'reference' on --backend robosuite)")
    p.add_argument("--starts", type=_nonnegative_int, default=0, metavar="N",
                   help="also judge on N perturbed starts, F..F+N-1 (init_noise=1.0, the same for every run)")
    p.add_argument("--first-start", type=_nonnegative_int, default=0, metavar="F",
                   help="the first of the --starts (default 0; 20: issue 36's fresh judge, whose starts 20-69 no "
                        "choice was tuned on)")
    p.add_argument("--env", choices=envs, default="two_arm_lift", help="env of a bare zip/team folder (default two_arm_lift)")
    p.add_argument("--set", nargs="+", action="extend", metavar="KEY=VALUE", default=[], help="env kwargs, e.g. horizon=100")
    p.add_argument("--json", metavar="FILE", help="write the results here instead of RUN/evaluation.json")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --json file (an earlier evaluation), "
                   "or the run's own record (RUN/evaluation*.json) when another sb3_aen version or other settings wrote "
                   "it (a shipped run's committed judge record): without it that record is kept and evaluate refused; "
                   "the same evaluation rerun replaces its record")
    p.set_defaults(func=_evaluate)

    p = sub.add_parser(
        "plot",
        help="learning curves (Figs 5-6) and pot-height trajectories (Fig 8) as PNG",
        description="Learning curves (episode return, mean and spread over the seeds of each algorithm), the "
        "noise-free evaluations during training, and the pot height over a noise-free episode of each run. "
        "Given TensorBoard log folders instead (a team or model trained in Python with tensorboard_log=DIR): "
        "tensorboard_scalars.png, one panel per scalar, one line per agent or run.",
    )
    p.add_argument("runs", nargs="+", metavar="RUN", type=pretrained.run_argument,
                   help="run folders (seeds of one algorithm are averaged), or TensorBoard log folders")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the PNG files")
    p.add_argument(
        "--x", choices=("episode", "timesteps"), default="episode", help="x axis of the learning curves (default episode)"
    )
    p.add_argument("--smooth", type=int, default=None,
                   help="moving-mean window: episodes of a run folder (default 20), logged points of TensorBoard logs "
                        "(default 1)")
    p.add_argument("--tags", nargs="+", metavar="TAG",
                   help="TensorBoard logs: the scalars to draw (default rollout/ep_rew_mean, the losses, then the rest)")
    p.add_argument("--no-trajectories", action="store_true", help="skip the pot-height figure (it may need a rollout per run)")
    p.add_argument("--overwrite", action="store_true", help="replace figures an earlier plot wrote into --out")
    p.add_argument("--scripted", action="store_true", help="add the scripted reference lift to the pot-height figure")
    p.set_defaults(func=_plot)

    p = sub.add_parser("video", help="render a noise-free episode of a run to GIF/MP4")
    p.add_argument("run", type=pretrained.run_argument,
                   help="a two-arm lift run folder"
                   " (or pretrained:aen_td3 / pretrained:td3)")
    p.add_argument("--out", required=True, metavar="FILE", help="output .gif or .mp4")
    p.add_argument("--overwrite", action="store_true", help="replace an existing video file")
    p.add_argument("--backend", choices=backends, default=None, help="default: the run's")
    p.add_argument("--delta", type=_delta, default=None, help="safety limit (m; default: the run's)")
    p.add_argument("--width", type=_positive_int, default=480)
    p.add_argument("--height", type=_positive_int, default=360)
    p.add_argument("--camera", default="frontview", help="robosuite camera (frontview, agentview, birdview, ...)")
    p.add_argument("--max-steps", type=_positive_int, default=None, help="stop after this many steps")
    p.add_argument(
        "--frame-every",
        type=_positive_int,
        default=1,
        help="keep every k-th frame (CPU rendering takes ~0.2-0.6 s a frame; default 1)",
    )
    p.set_defaults(func=_video)

    p = sub.add_parser(
        "seeds",
        help="several seeds in parallel processes, one summary (successes out of N)",
        description="Train --algo for each seed, --jobs processes at a time (or as tasks on a Ray cluster with "
        "--ray, docs/cluster.md). Each seed is a run folder "
        "OUT/<algo>_seed<N>; OUT/seeds_<algo>.json is updated whenever a seed finishes. --resume skips "
        "finished seeds and continues interrupted ones.",
    )
    p.add_argument("--algo", choices=algos, required=True)
    p.add_argument("--seeds", default="0-9", help="seeds: ranges and lists such as 0-9 or 0,2,5-7 (default 0-9)")
    p.add_argument("--jobs", type=_positive_int, default=1, help="parallel processes (default 1)")
    p.add_argument("--timesteps", type=_positive_int, default=None, help="steps per seed (default: the file's n_timesteps)")
    p.add_argument("--out", default="runs", help="parent folder of the seed runs (default runs)")
    p.add_argument("--resume", action="store_true", help="keep finished seeds, run the others")
    p.add_argument("--backend", choices=backends, default="mujoco")
    p.add_argument("--env", choices=envs, default="two_arm_lift")
    p.add_argument("--hyperparams", metavar="FILE")
    p.add_argument("--set", nargs="+", action="extend", metavar="KEY=VALUE", default=[])
    p.add_argument("--eval-freq", type=int, default=5000)
    p.add_argument("--eval-episodes", type=_positive_int, default=1)
    _eval_starts_option(p)
    p.add_argument(
        "--ray",
        nargs="?",
        const=True,
        default=None,
        metavar="ADDRESS",
        help="run each seed as a task on a Ray cluster (head:6379, auto, local; alone: RAY_ADDRESS or the cluster "
        "on this machine, else a local one); OUT must be a folder every node sees. Needs pip install -e "
        "'.[cluster]' (docs/cluster.md)",
    )
    p.add_argument("--ray-cpus", type=float, default=1.0, metavar="N", help="CPUs Ray reserves per seed (default 1)")
    p.set_defaults(func=_seeds)

    p = sub.add_parser(
        "record",
        help="record demonstrations (a Minari dataset) from the scripted lift or a trained team",
        description="Run a policy for N episodes on a preset's training env and write what it did as a Minari "
        "dataset folder (per agent: observations, actions, rewards, episode ends; the shared features; the env's "
        "settings). `sb3-aen train --demos OUT` pre-fills every learner's replay buffer with it. From Python, any "
        "{agent: obs} -> {agent: action} callable (a teleop device) records with "
        "sb3_aen.multiagent.demonstrations.record_demonstrations.",
    )
    p.add_argument("out", help="dataset folder to write")
    p.add_argument("--policy", required=True, type=_run_or_scripted,
                   help="'scripted' (the two-arm lift's scripted reference lift), a team run folder or pretrained:NAME")
    p.add_argument("--episodes", type=_positive_int, default=10, help="episodes to record (default 10)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first reset and of the noise (default 0)")
    p.add_argument("--noise-std", type=float, default=None,
                   help="add N(0, STD) to every action in SB3's rescaled [-1, 1] units (the warm-up's 0.1; default none)")
    p.add_argument("--algo", choices=algos, default="aen_td3",
                   help="whose preset's training env to record on (default aen_td3; a run: the run's env)")
    p.add_argument("--env", choices=envs, default="two_arm_lift", help="two_arm_lift (default) or cooperative")
    p.add_argument("--backend", choices=backends, default="mujoco", help="mujoco (default) or robosuite")
    p.add_argument("--set", nargs="+", action="extend", metavar="KEY=VALUE", default=[],
                   help="override the env's settings, e.g. --set env_kwargs.init_noise=0")
    p.add_argument("--no-progress-bar", dest="progress_bar", action="store_false", help="no progress bar")
    p.add_argument("--overwrite", action="store_true", help="replace a dataset sb3-aen wrote at OUT")
    p.set_defaults(func=_record)

    p = sub.add_parser(
        "demo",
        help="the end-to-end demo: train briefly, evaluate, plot, export, replay at 20 Hz",
        description="A few minutes on 2 CPU cores: AEN-TD3 and centralized TD3 learn the fast cooperative "
        "bar-lift (visible learning), a short two-arm lift run, evaluation, plots, export and a 20 Hz "
        "controller replay in the simulator; shipped checkpoints under checkpoints/ are evaluated and "
        "replayed too. Everything goes to --out, with a README.md summary.",
    )
    p.add_argument("--out", default="demo_out", help="output folder (default demo_out)")
    p.add_argument("--quick", action="store_true", help="smaller budgets (for tests)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing demo folder")
    p.set_defaults(func=_demo)

    try:
        from sb3_aen.deploy.cli import add_deploy_parser, add_export_parser
    except ImportError as exc:  # the export/deploy stack is optional
        _missing = str(exc)

        for name in ("export", "deploy"):
            q = sub.add_parser(name, help=f"(unavailable: {_missing})")
            q.add_argument("rest", nargs=argparse.REMAINDER)
            q.set_defaults(func=lambda a, m=_missing: _fail(f"{a.command} is unavailable: {m}"))
    else:
        add_export_parser(sub)
        add_deploy_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sb3-aen`` console script; returns the exit status."""
    from sb3_aen.registry import MissingExtraError
    from sb3_aen.workflows.config import ConfigError

    parser = build_parser()
    args = parser.parse_args(list(argv) if argv is not None else None)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:
        # a bare Ctrl-C carries no text: say what happened rather than print "sb3-aen: "
        print(f"{PROG}: {str(exc).strip() or 'interrupted (Ctrl-C)'}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (ConfigError, FileNotFoundError, NotADirectoryError, FileExistsError) as exc:
        return _fail(_one_line(exc))
    except MissingExtraError as exc:  # --algo aen_tqc without sb3-contrib: what to install
        return _fail(_one_line(exc))
    except ValueError as exc:  # bad input detected deeper down (env, SB3): still one line
        return _fail(_one_line(exc))
    except OSError as exc:  # a read-only or full destination, a permission: the file and the reason, not a traceback
        return _fail(_os_error(exc))


def _os_error(exc: OSError) -> str:
    where = exc.filename if exc.filename is not None else ""
    why = exc.strerror or _one_line(exc)
    return f"cannot write or read {where}: {why}" if where else why


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


if __name__ == "__main__":
    sys.exit(main())
