"""``sb3-aen demo``: the README's end-to-end run, a few minutes on 2 CPU cores, everything in one folder.

1. **Learning you can see**: AEN-TD3 teams and centralized TD3 on the fast cooperative bar-lift, two seeds
   each, in parallel processes (``sb3-aen seeds``); learning curves with mean and spread over the seeds.
2. **The real task, briefly**: a short AEN-TD3 run on the two-arm lift (real MuJoCo physics); far too short
   to learn the lift (that takes ~10^5 steps), it shows the run folder, metrics and evaluation.
3. **Evaluation** of every run (noise-free), and of the scripted reference lift, as a table and JSON.
4. **Plots**: learning curves (paper Figs 5-6), noise-free evaluations, pot-height trajectories (Fig 8).
5. **Export and 20 Hz replay**: the two-arm lift run is exported (ONNX + manifest) and replayed through the
   standalone controller in the simulator; so is the scripted lift (the controller's reference).
6. **Shipped checkpoints** under a checkout's ``checkpoints/td3`` and ``checkpoints/aen_td3`` (run folders), else
   the installed package's (``pretrained:td3``, ``pretrained:aen_td3``: :mod:`sb3_aen.pretrained`): evaluated,
   added to the height figure, exported, replayed at 20 Hz, and the best one recorded as a GIF.

Each step prints the ``sb3-aen`` command that does the same thing on its own.

The steps import what they run (torch and SB3, MuJoCo, the exporter and onnx) inside the functions that run them:
``import sb3_aen.demo`` and ``sb3-aen --help`` stay fast.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sb3_aen import pretrained
from sb3_aen.cli import main
from sb3_aen.workflows.config import ConfigError, hyperparams_dir
from sb3_aen.workflows.run_envs import make_parallel_env
from sb3_aen.workflows.io import atomic_write_json, atomic_write_text, read_json
from sb3_aen.workflows.plotting import plot_height_trajectories, run_label
from sb3_aen.workflows.runs import RunError, read_run

# Budgets: (cooperative steps per seed, two-arm lift steps, two-arm lift horizon, replay policy steps)
_FULL: dict[str, Any] = {
    "coop_steps": 2000, "coop_seeds": "0-1", "lift_steps": 300, "lift_horizon": 200, "replay_steps": 200, "video": True}
_QUICK: dict[str, Any] = {
    "coop_steps": 400, "coop_seeds": "0", "lift_steps": 40, "lift_horizon": 20, "replay_steps": 20, "video": False}
# The cooperative bar-lift learns within ~2k steps with these (see tests/test_coordinator_learning.py).
_COOP_SET = ["learning_starts=300", "gamma=0.9", "tau=0.01", "noise_std=0.2", "buffer_size=50000"]


def shipped_checkpoints(roots: Sequence[Path] | None = None) -> dict[str, Path]:
    """``{"td3": path, "aen_td3": path}``: the shipped run folders under a checkout's ``checkpoints/`` (the full ones),
    else the installed package's policy-only copies (:mod:`sb3_aen.pretrained`, what a pip install has)."""
    roots = list(roots) if roots is not None else [hyperparams_dir().parents[1] / "checkpoints", Path.cwd() / "checkpoints",
                                                   pretrained.directory()]
    found: dict[str, Path] = {}
    for root in roots:
        for name in ("td3", "aen_td3"):
            path = root / name
            if name in found or not path.is_dir():
                continue
            try:
                read_run(path)
            except RunError as exc:
                print(f"demo: skipping {path}: {exc}")
                continue
            found[name] = path
    return found


class _Log:
    def __init__(self, out: Path) -> None:
        self.out = out
        self.lines: list[str] = []
        self.t0 = time.time()

    def step(self, title: str) -> None:
        line = f"\n== [{time.time() - self.t0:5.0f} s] {title}"
        print(line, flush=True)
        self.lines.append(line.strip())

    def command(self, argv: Sequence[object]) -> None:  # str() of each: numbers and paths too
        text = "$ sb3-aen " + " ".join(str(a) for a in argv)
        print(text, flush=True)
        self.lines.append(text)

    def note(self, text: str) -> None:
        print(text, flush=True)
        self.lines.append(text)


def _cli(log: _Log, argv: Sequence[object], quiet: bool = False) -> int:  # str() of each: numbers and paths too
    log.command(argv)
    if not quiet:
        return main([str(a) for a in argv])
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main([str(a) for a in argv])
    return rc


def _export_available() -> str | None:
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401

        import sb3_aen.deploy.cli
        import sb3_aen.export  # noqa: F401
    except ImportError as exc:
        return str(exc)
    return None


def _is_demo_folder(folder: Path) -> bool:
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(summary, dict) and {"budget", "steps"} <= set(summary)


def run_demo(out_dir: str | os.PathLike = "demo_out", quick: bool = False, overwrite: bool = False) -> dict[str, Any]:  # noqa: C901 - a linear script of six steps
    """Run the demo into ``out_dir``; returns the report (also ``out_dir/summary.json`` and ``README.md``)."""
    from sb3_aen.workflows.evaluation import evaluate_run, format_table, rollout_team, summarize

    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        # only an earlier demo's output is replaced (that is what `make demo` expects), with or without
        # --overwrite: a folder that is not one is never deleted
        if not _is_demo_folder(out):
            raise ConfigError(f"{out} exists and is not an earlier demo folder; the demo replaces only its own output. "
                              "Choose another --out")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    budget = _QUICK if quick else _FULL
    log = _Log(out)
    report: dict[str, Any] = {"quick": quick, "budget": budget, "steps": {}}
    runs_dir = out / "runs"

    # 1. cooperative bar-lift: visible learning, several seeds in parallel
    log.step("1/6 learning on the fast cooperative bar-lift (AEN-TD3 team vs centralized TD3)")
    coop_runs: list[Path] = []
    for algo in ("aen_td3", "td3"):
        argv = [
            "seeds",
            "--algo",
            algo,
            "--env",
            "cooperative",
            "--seeds",
            budget["coop_seeds"],
            "--jobs",
            "2",
            "--timesteps",
            budget["coop_steps"],
            "--out",
            runs_dir / "cooperative",
            "--eval-freq",
            500,
            "--eval-episodes",
            10,
            "--set",
            *_COOP_SET,
        ]
        rc = _cli(log, argv)
        report["steps"][f"cooperative_{algo}"] = rc
        coop_runs += sorted((runs_dir / "cooperative").glob(f"{algo}_seed*"))

    # 2. a short two-arm lift run
    log.step("2/6 a short AEN-TD3 run on the two-arm lift (MuJoCo backend)")
    lift_run = runs_dir / "two_arm_lift" / "aen_td3_seed0"
    argv = [
        "train",
        "--algo",
        "aen_td3",
        "--seed",
        0,
        "--timesteps",
        budget["lift_steps"],
        "--out",
        lift_run,
        "--eval-freq",
        0,
        "--no-progress-bar",
        "--set",
        f"learning_starts={budget['lift_steps'] // 2}",
        f"env_kwargs.horizon={budget['lift_horizon']}",
    ]
    report["steps"]["two_arm_lift_train"] = _cli(log, argv)

    # 3. evaluation (noise-free), including shipped checkpoints and the scripted reference lift
    log.step("3/6 noise-free evaluation")
    shipped = shipped_checkpoints()
    if shipped:
        log.note(f"shipped checkpoints: {', '.join(f'{k} ({v})' for k, v in shipped.items())}")
    else:
        log.note("no shipped checkpoints under checkpoints/ nor in the installed package (sb3_aen/pretrained/)")
    rows = []
    for path in [*coop_runs, lift_run, *shipped.values()]:
        log.command(["evaluate", path, "--episodes", 10 if read_run(path, require_model=False).env == "cooperative" else 1])
        episodes = 10 if read_run(path, require_model=False).env == "cooperative" else 1
        # A shipped checkpoint is read, never written to: its evaluation goes into the demo's folder.
        inside = Path(path).resolve().is_relative_to(out.resolve())
        result = evaluate_run(path, episodes=episodes, out=None if inside else out / f"evaluation_{Path(path).name}.json")
        result["run"] = str(Path(path).relative_to(out)) if Path(path).is_relative_to(out) else str(path)
        rows.append(result)
    from sb3_aen.envs.two_arm_lift import ScriptedLift

    env = make_parallel_env("two_arm_lift", "mujoco", {"shared_features": True, "horizon": budget["lift_horizon"]})
    scripted = rollout_team(ScriptedLift(env.model), env)
    env.close()
    scripted_row = {**summarize([scripted]), "run": "scripted reference lift"}
    rows.append(scripted_row)
    table = format_table(rows)
    log.note(table)
    atomic_write_json(
        out / "evaluation.json", {"evaluations": [{k: v for k, v in r.items() if k != "episode_records"} for r in rows]}
    )

    # 4. plots
    log.step("4/6 plots")
    figures = out / "figures"
    rc = _cli(log, ["plot", *coop_runs, "--out", figures / "cooperative", "--smooth", 10])
    report["steps"]["plot_cooperative"] = rc
    traj = {
        f"{run_label(read_run(lift_run))} after {budget['lift_steps']} steps": rows[len(coop_runs)]["episode_records"][0][
            "heights"
        ]
    }
    for path in shipped.values():
        rec = next(r for r in rows if r["run"] == str(path))
        traj[f"{run_label(read_run(path))} (shipped checkpoint)"] = rec["episode_records"][0]["heights"]
    traj["scripted reference lift"] = scripted["heights"]
    fig8 = plot_height_trajectories(traj, figures / "height_trajectories.png")
    log.command(["plot", lift_run, *shipped.values(), "--scripted", "--out", figures])
    log.note(f"written: {fig8}")

    # 5. export + 20 Hz replay in the simulator
    log.step("5/6 export and 20 Hz controller replay in the simulator")
    missing = _export_available()
    replays: dict[str, Any] = {}
    if missing:
        log.note(f"export/deploy not available ({missing}); skipped")
    else:
        targets = {"two_arm_lift_short_run": lift_run, **{f"shipped_{k}": v for k, v in shipped.items()}}
        for name, path in targets.items():
            export_dir = out / "export" / name
            rc = _cli(log, ["export", path, "--out", export_dir, "--overwrite"])
            if rc != 0:
                replays[name] = {"export_rc": rc}
                continue
            log.command(
                ["deploy", export_dir, "--sim", "--policy-steps", budget["replay_steps"], "--out", out / "replay" / name]
            )
            shared = read_run(path).env_kwargs.get("shared_features", False)
            replay = replay_export(export_dir, out / "replay" / name, budget["replay_steps"], {"shared_features": shared})
            replays[name] = {"export_rc": 0, "replay": replay}
            log.note(f"replay {name}: {replay}")
            if not replay.get("success"):
                log.note(f"(the replay of {name} did not lift the pot above 1.3 m: expected for a briefly trained policy)")
        rc = _cli(
            log,
            [
                "deploy",
                "--scripted",
                "--sim",
                "--policy-steps",
                budget["replay_steps"],
                "--compare",
                "--out",
                out / "replay" / "scripted",
            ],
        )
        replays["scripted"] = {"replay_rc": rc, **_replay_summary(out / "replay" / "scripted")}
    report["replays"] = replays

    # 6. a video of the best policy available
    log.step("6/6 video")
    if budget["video"]:
        best = shipped.get("aen_td3") or shipped.get("td3")
        try:
            if best is not None:
                _cli(log, ["video", best, "--out", out / "video.gif", "--width", 240, "--height", 180, "--frame-every", 4])
            else:
                _scripted_video(out / "video.gif")
                log.note(f"written: {out / 'video.gif'} (scripted reference lift; no shipped checkpoint to film)")
        except Exception as exc:  # rendering needs OSMesa; the demo goes on without it
            log.note(f"video skipped: {type(exc).__name__}: {exc}")
    else:
        log.note("video skipped (--quick)")

    report["wall_s"] = time.time() - log.t0
    report["evaluations"] = [{k: v for k, v in r.items() if k != "episode_records"} for r in rows]
    report["shipped_checkpoints"] = {k: str(v) for k, v in shipped.items()}
    atomic_write_json(out / "summary.json", report)
    _write_readme(out, log, table, report)
    return report


def replay_export(
    export_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    policy_steps: int = 200,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Replay an export folder through the 20 Hz controller in the simulator (what ``sb3-aen deploy --sim`` does),
    with the simulator built from ``env_kwargs`` (e.g. the run's ``shared_features``, which the policy observes)."""
    from sb3_aen.deploy.controller import replay_in_sim
    from sb3_aen.deploy.policy import TeamPolicy
    from sb3_aen.deploy.runlog import plot_runs as plot_replays

    policy = TeamPolicy(export_dir)
    # env_kwargs None: replay_in_sim picks the shared features the policy observes
    run = replay_in_sim(policy, label="20 Hz interpolated", policy_steps=policy_steps, env_kwargs=env_kwargs)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run.log.write_csv(out / "run0_interp.csv")
    plot_replays({run.label: run.log}, out / "command_profile.png")
    row = run.row()
    atomic_write_json(out / "summary.json", {"runs": [row]})
    return row


def _replay_summary(folder: Path) -> dict[str, Any]:
    file = folder / "summary.json"
    if not file.is_file():
        return {}
    runs = read_json(file).get("runs", [])
    return {"replay": runs[0]} if runs else {}


def _scripted_video(path: Path) -> None:
    from sb3_aen.envs.two_arm_lift import ScriptedLift
    from sb3_aen.workflows.video import record_policy_video

    env = make_parallel_env("two_arm_lift", "mujoco", {"render_mode": "rgb_array", "render_width": 240, "render_height": 180})
    try:
        record_policy_video(env, ScriptedLift(env.model), path, frame_every=4)
    finally:
        env.close()


def _write_readme(out: Path, log: _Log, table: str, report: dict[str, Any]) -> None:
    figures = sorted(p.relative_to(out) for p in (out / "figures").rglob("*.png"))
    lines = [
        "# sb3-aen demo output",
        "",
        f"Made by `sb3-aen demo{' --quick' if report['quick'] else ''}` in {report['wall_s']:.0f} s.",
        "",
        "## Noise-free evaluation",
        "",
        "```",
        table,
        "```",
        "",
        "## Figures",
        "",
        *[f"- [{p}]({p})" for p in figures],
        "",
        "## Layout",
        "",
        "- `runs/cooperative/`: AEN-TD3 and TD3 run folders on the fast bar-lift (one per seed) and `seeds_*.json`",
        "- `runs/two_arm_lift/aen_td3_seed0/`: the short two-arm lift run (team/, episodes.csv, tb/, config...)",
        "- `evaluation.json`, `summary.json`: the numbers above",
        "- `export/`, `replay/`: ONNX exports and 20 Hz controller replays (CSV logs, command profile plots)",
        "- `video.gif`: one rendered episode",
        "",
        "## What ran (each line works on its own)",
        "",
        "```",
        *log.lines,
        "```",
        "",
    ]
    atomic_write_text(out / "README.md", "\n".join(lines))
