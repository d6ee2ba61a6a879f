"""Why do learned lifts drop the pot? Scripted probes, then one learned checkpoint replayed with contact logging.

The learning study (docs/RESULTS.md) found noise-free episodes that lift the pot to ~1.4 m and then lose it
(final height 0.87-0.88 m, tilt ~1 rad) without tripping the safety limit. This script separates the causes:

1. the scripted lift (both grippers' orientation held by feedback) lifted higher, tilted (one arm lower),
   or with extra wrist rotation: does the grasp survive?
2. a learned checkpoint (``--run``): at which step does which gripper lose contact with the pot, and how far
   had that gripper's axis turned from vertical?

3. ``--starts``: a learned checkpoint replayed from perturbed starts (``init_noise=1.0``, ``reset(seed=s)``, the
   starts ``sb3-aen evaluate --starts N`` judges on) with, per control step and per gripper: the normal contact
   force on the pot, the handle's slip and rotation in the grip frame, the gripper axis' tilt from vertical; and
   the pot's height and tilt and the signed gripper-distance deviation (the safety limit's quantity). Each episode
   is summarized: how it ended (lift / drop without safety stop / safety stop / not lifted), the first step a
   gripper lost contact and which, and force, slip and turn at the step before.

    python benchmarks/probe_pot_drop.py                       # scripted probes only
    python benchmarks/probe_pot_drop.py --run runs/study/td3/td3_seed2 runs/study/aen_td3/aen_td3_seed1
    MUJOCO_GL=osmesa taskset -c 0 python benchmarks/probe_pot_drop.py --run RUN --starts 0,3,7 --physics reference \
        --trace-csv trace.csv --out drops.md                  # perturbed starts, contact logging (no scripted probes)

The measurements (force, slip, turn) are those of ``benchmarks/probe_grip.py`` (its ``GripMonitor``). The replay
reads the run folder only (it writes nothing into it).
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from sb3_aen.common.files import atomic_path, atomic_write
from sb3_aen.envs.two_arm_lift import parallel_env
from sb3_aen.envs.two_arm_lift.scripted import ScriptedLift
from sb3_aen.envs.two_arm_lift.task import AGENTS


def scripted_episode(env, lift: float = 0.52, right_lag: float = 0.0, wrist_extra: float = 0.0) -> dict[str, float]:
    obs, _ = env.reset()
    left, right = ScriptedLift(env.model, lift=lift), ScriptedLift(env.model, lift=lift - right_lag)
    heights, tilts, devs = [], [], []
    for _ in range(env.config.horizon):
        acts = {"left": left.arm_action("left", obs["left"][:6]), "right": right.arm_action("right", obs["right"][:6])}
        for a in AGENTS:
            acts[a][2] += wrist_extra
        obs, _, term, trunc, info = env.step(acts)
        heights.append(info["left"]["pot_height"])
        tilts.append(info["left"]["tilt"])
        devs.append(info["left"]["gripper_dist_dev"])
        if term["left"] or trunc["left"]:
            break
    return {
        "steps": len(heights),
        "max_height": max(heights),
        "final_height": heights[-1],
        "max_tilt": max(tilts),
        "max_dev_cm": 100 * max(devs),
        "safety_stop": bool(term["left"]),
    }


def gripper_contacts(env) -> set[int]:
    """Which grippers (0 = left, 1 = right) touch the pot now."""
    model, data, pot = env.model, env.backend.data, env.backend.index.pot_body
    touching = set()
    for i in range(data.ncon):
        bodies = {int(model.geom_bodyid[data.contact[i].geom1]), int(model.geom_bodyid[data.contact[i].geom2])}
        if pot not in bodies:
            continue
        for body in bodies - {pot}:
            name = model.body(body).name
            for g in (0, 1):
                if name.startswith(f"gripper{g}_"):
                    touching.add(g)
    return touching


def replay(run_dir: str) -> None:
    from sb3_aen.workflows.evaluation import load_run_policy, make_eval_env, run_env_kwargs
    from sb3_aen.workflows.runs import read_run

    run = read_run(run_dir)
    backend, kwargs = run_env_kwargs(run)
    env = make_eval_env(run, backend, kwargs)
    policy = load_run_policy(run, env)
    team = run.kind == "team"
    lift = env if team else env.unwrapped.parallel  # the PettingZoo env behind the centralized view
    obs, _ = env.reset()
    index, data = lift.backend.index, lift.backend.data
    for step in range(1, lift.config.horizon + 1):
        if team:
            shared = np.asarray(lift.shared_observation(), dtype=np.float32) if policy.uses_shared_features else None
            obs, _, terms, truncs, infos = env.step(policy.predict(obs, deterministic=True, shared_obs=shared))
            info, done = infos["left"], any(terms.values()) or any(truncs.values())
        else:
            obs, _, term, trunc, info = env.step(policy.predict(obs, deterministic=True)[0])
            done = term or trunc
        touching = gripper_contacts(lift)
        if touching != {0, 1} or done:
            axes = [data.site_xmat[index.grip_site[g]].reshape(3, 3)[:, 2] for g in (0, 1)]
            turned = [float(np.degrees(np.arccos(min(1.0, -a[2])))) for a in axes]
            print(
                f"{run_dir}: step {step}: grippers touching the pot {sorted(touching)} (0 left, 1 right); pot height "
                f"{info['pot_height']:.3f} m, tilt {np.degrees(info['tilt']):.1f} deg; gripper axes off vertical: "
                f"left {turned[0]:.1f} deg, right {turned[1]:.1f} deg"
            )
            return


# -- replay of a checkpoint from perturbed starts, with contact logging -----------------------------------------
START_NOISE = 1.0  # init_noise of the judged perturbed starts (sb3_aen.workflows.evaluation.JUDGE_INIT_NOISE)
TRACE_COLUMNS = (
    "run", "physics", "start", "step", "pot_height", "pot_tilt_deg", "gripper_dist_dev_mm",
    "force_left_N", "force_right_N", "slip_left_mm", "slip_right_mm",
    "slip_left_x_mm", "slip_left_y_mm", "slip_left_z_mm", "slip_right_x_mm", "slip_right_y_mm", "slip_right_z_mm",
    "handle_turn_left_deg", "handle_turn_right_deg", "axis_tilt_left_deg", "axis_tilt_right_deg",
    "act_left_0", "act_left_1", "act_left_2", "act_right_0", "act_right_1", "act_right_2",
    "safety_stop", "is_success",
)
"""Per-step log columns (``--trace-csv``). ``gripper_dist_dev_mm``: grip-site distance minus its start value
(signed: > 0 the arms pull the pot apart, < 0 they squeeze it; the safety limit is |dev| > delta). ``slip_*``:
the handle site's displacement since the start in the grip site's frame (norm and x/y/z; z is the gripper axis).
``handle_turn_*``: the handle's rotation in the grip frame since the start. ``axis_tilt_*``: angle of the grip
site's z axis (the gripper axis, pointing down at the start) from the downward vertical. ``act_*``: the policy's
joint velocity commands (rad/s: shoulder_lift, elbow, wrist_1)."""


def _probe_grip():
    """``benchmarks/probe_grip.py`` as a module (not a package: loaded by path)."""
    name = "probe_grip"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, Path(__file__).resolve().with_name("probe_grip.py"))
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def parse_starts(text: str) -> list[int]:
    """``"0,3,7"`` or ``"0-4,9"`` -> [0, 3, 7] / [0, 1, 2, 3, 4, 9]."""
    starts: list[int] = []
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        lo, sep, hi = item.partition("-")
        starts += list(range(int(lo), int(hi) + 1)) if sep else [int(item)]
    if not starts or min(starts) < 0:
        raise ValueError(f"--starts needs start indices >= 0, got {text!r}")
    return starts


def axis_tilt_deg(data, index) -> np.ndarray:
    """(2,) angle (deg) of each grip site's z axis (the gripper axis) from the downward vertical."""
    axes = [data.site_xmat[index.grip_site[g]].reshape(3, 3)[:, 2] for g in (0, 1)]
    return np.array([np.degrees(np.arccos(np.clip(-a[2], -1.0, 1.0))) for a in axes])


def replay_starts(run_dir: str, starts: list[int], physics: str = "reference",
                  env_overrides: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """Replay ``run_dir``'s checkpoint (deterministic) from each perturbed start on ``physics``.

    The env is the judge's (``run_env_kwargs``: no randomization) with ``init_noise=1.0``, plus ``env_overrides``
    (e.g. ``{"horizon": 5}``). Returns one dict per start: ``"summary"`` (see :func:`summarize_episode`) and
    ``"rows"`` (the per-step log, one dict per control step with the keys of :data:`TRACE_COLUMNS`).
    """
    from sb3_aen.workflows.evaluation import load_run_policy, make_eval_env, run_env_kwargs
    from sb3_aen.workflows.runs import read_run

    grip = _probe_grip()
    run = read_run(run_dir)
    overrides = {"init_noise": START_NOISE, **dict(env_overrides or {})}
    backend, kwargs = run_env_kwargs(run, env_overrides=overrides, physics=physics)
    env = make_eval_env(run, backend, kwargs)
    episodes = []
    try:
        policy = load_run_policy(run, env)
        team = run.kind == "team"
        lift = env if team else env.unwrapped.parallel  # the PettingZoo env behind the centralized view
        for start in starts:
            episodes.append(_replay_one(env, lift, policy, team, grip, str(run_dir), physics, start))
    finally:
        env.close()
    return episodes


def _replay_one(env, lift, policy, team: bool, grip, run_label: str, physics: str, start: int) -> dict[str, Any]:
    obs, _ = env.reset(seed=start)
    data, index = lift.backend.data, lift.backend.index
    monitor = grip.GripMonitor(lift)
    monitor.start()
    rel0 = [monitor._relative(r)[0] for r in (0, 1)]
    rows: list[dict[str, Any]] = []
    info: dict[str, Any] = {}
    terminated = False
    for step in range(1, lift.config.horizon + 1):
        if team:
            shared = np.asarray(lift.shared_observation(), dtype=np.float32) if policy.uses_shared_features else None
            actions = policy.predict(obs, deterministic=True, shared_obs=shared)
            obs, _, terms, truncs, infos = env.step(actions)
            info, done = infos["left"], any(terms.values()) or any(truncs.values())
            terminated = any(terms.values())
            act = np.concatenate([np.asarray(actions[a], dtype=float).ravel() for a in AGENTS])
        else:
            action = policy.predict(obs, deterministic=True)[0]
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            act = np.asarray(action, dtype=float).ravel()
        forces = monitor.normal_forces()
        slip, turn = monitor.slip()
        disp = [monitor._relative(r)[0] - rel0[r] for r in (0, 1)]
        tilt_axes = axis_tilt_deg(data, index)
        row = {
            "run": run_label, "physics": physics, "start": start, "step": step,
            "pot_height": float(info["pot_height"]), "pot_tilt_deg": float(np.degrees(info["tilt"])),
            "gripper_dist_dev_mm": 1000 * (index.gripper_distance(data) - lift.d0),
            "force_left_N": float(forces[0]), "force_right_N": float(forces[1]),
            "slip_left_mm": 1000 * float(slip[0]), "slip_right_mm": 1000 * float(slip[1]),
            "handle_turn_left_deg": float(np.degrees(turn[0])), "handle_turn_right_deg": float(np.degrees(turn[1])),
            "axis_tilt_left_deg": float(tilt_axes[0]), "axis_tilt_right_deg": float(tilt_axes[1]),
            "safety_stop": bool(info.get("safety_stop", False)), "is_success": info.get("is_success"),
        }
        for r, side in enumerate(AGENTS):
            for k, axis in enumerate("xyz"):
                row[f"slip_{side}_{axis}_mm"] = 1000 * float(disp[r][k])
            for k in range(3):
                row[f"act_{side}_{k}"] = float(act[3 * r + k]) if act.size == 6 else float("nan")
        rows.append(row)
        if done:
            break
    summary = summarize_episode(rows, info, terminated, success_height=lift.config.success_height)
    summary.update(run=run_label, physics=physics, start=start)
    return {"summary": summary, "rows": rows}


def summarize_episode(rows: list[dict[str, Any]], info: dict[str, Any], terminated: bool,
                      success_height: float = 1.3) -> dict[str, Any]:
    """How the episode ended, and the first loss of contact (force 0) of either gripper with what came before.

    ``outcome``: ``lift`` (the env's success), ``safety stop`` (|dev| > delta ended it), ``drop (no safety
    stop)`` (the pot was above ``success_height`` and ended below it), ``sim unstable`` or ``not lifted``.
    ``lost_step`` / ``lost_by``: the first step at which a gripper's normal force on the pot is 0 and which
    gripper(s) (``left``, ``right`` or ``both`` in the same step; ``None``: contact held to the end). ``before``:
    the logged values at the step before that loss (or at the last step when contact was kept).
    """
    heights = np.array([r["pot_height"] for r in rows])
    forces = np.array([[r["force_left_N"], r["force_right_N"]] for r in rows])
    if info.get("is_success"):
        outcome = "lift"
    elif info.get("sim_unstable"):
        outcome = "sim unstable"
    elif info.get("safety_stop", terminated):
        outcome = "safety stop"
    elif heights.max() > success_height:
        outcome = "drop (no safety stop)"
    else:
        outcome = "not lifted"
    lost = {}
    for r, side in enumerate(AGENTS):
        off = np.flatnonzero(forces[:, r] <= 0.0)
        lost[side] = int(off[0]) + 1 if off.size else None  # 1-based control step
    first = min((s for s in lost.values() if s is not None), default=None)
    lost_by = None
    if first is not None:
        sides = [side for side, s in lost.items() if s == first]
        lost_by = sides[0] if len(sides) == 1 else "both"
    before = rows[max(first - 2, 0)] if first is not None else rows[-1]
    held = slice(0, first - 1 if first is not None else len(rows))  # steps with both grippers in contact
    devs = np.array([r["gripper_dist_dev_mm"] for r in rows])
    k_dev = int(np.argmax(np.abs(devs)))
    return {
        "outcome": outcome,
        "steps": len(rows),
        "max_height": float(heights.max()),
        "final_height": float(heights[-1]),
        "max_tilt_deg": float(max(r["pot_tilt_deg"] for r in rows)),
        "max_abs_dev_mm": float(devs[k_dev]),  # signed value at the largest |dev|
        "max_abs_dev_step": k_dev + 1,
        "lost_step": first,
        "lost_left": lost["left"],
        "lost_right": lost["right"],
        "lost_by": lost_by,
        "force_step1": (float(forces[0, 0]), float(forces[0, 1])),
        "force_median_held": tuple(float(np.median(forces[held, r])) if forces[held].size else float("nan")
                                   for r in (0, 1)),
        "force_min_held": tuple(float(forces[held, r].min()) if forces[held].size else float("nan") for r in (0, 1)),
        "before": {k: before[k] for k in TRACE_COLUMNS if k not in ("run", "physics", "start")},
        "final_contact": (bool(forces[-1, 0] > 0), bool(forces[-1, 1] > 0)),
    }


def judged_records(run_dir: str, physics: str) -> dict[int, dict[str, Any]]:
    """{start: episode record} from the run's ``evaluation*starts*.json`` judged on ``physics`` (if any)."""
    out: dict[int, dict[str, Any]] = {}
    for file in sorted(Path(run_dir).glob("evaluation*starts*.json")):
        try:
            result = json.loads(file.read_text())
        except (OSError, ValueError):
            continue
        if result.get("physics") == physics and result.get("starts"):
            out = dict(enumerate(result["starts"].get("episode_records", [])))
    return out


def starts_table(episodes: list[dict[str, Any]], judged: dict[tuple[str, str], dict]) -> list[str]:
    """Markdown tables of the episode summaries."""
    lines = [
        "| run | physics | start | outcome (step) | max / final height (m) | max tilt (deg) | largest dev (mm, at step) "
        "| contact first lost: step, gripper | before loss: force L / R (N) | slip L / R (mm) | handle turn L / R (deg) "
        "| axis tilt L / R (deg) | pot tilt (deg) | dev (mm) | judge's record (success, steps, final m) |",
        "|---|---|---:|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for ep in episodes:
        s, b = ep["summary"], ep["summary"]["before"]
        rec = judged.get((s["run"], s["physics"]), {}).get(s["start"])
        rec_text = "-" if rec is None else f"{rec['success']}, {rec['length']}, {rec['final_height']:.3f}"
        lost = "kept" if s["lost_step"] is None else f"{s['lost_step']}, {s['lost_by']}"
        if s["lost_step"] is not None and s["lost_by"] != "both":
            other = "right" if s["lost_by"] == "left" else "left"
            lost += f" ({other}: {s[f'lost_{other}'] or 'kept'})"
        lines.append(
            f"| {Path(s['run']).name} | {s['physics']} | {s['start']} | {s['outcome']} ({s['steps']}) | "
            f"{s['max_height']:.3f} / {s['final_height']:.3f} | {s['max_tilt_deg']:.1f} | "
            f"{s['max_abs_dev_mm']:+.1f} ({s['max_abs_dev_step']}) | {lost} | "
            f"{b['force_left_N']:.1f} / {b['force_right_N']:.1f} | {b['slip_left_mm']:.1f} / {b['slip_right_mm']:.1f} | "
            f"{b['handle_turn_left_deg']:.1f} / {b['handle_turn_right_deg']:.1f} | "
            f"{b['axis_tilt_left_deg']:.1f} / {b['axis_tilt_right_deg']:.1f} | {b['pot_tilt_deg']:.1f} | "
            f"{b['gripper_dist_dev_mm']:+.1f} | {rec_text} |"
        )
    lines += [
        "",
        "| run | physics | start | outcome | force L / R at step 1 (N) | median force L / R while both hold (N) "
        "| min force L / R while both hold (N) |",
        "|---|---|---:|---|---:|---:|---:|",
    ]
    for ep in episodes:
        s = ep["summary"]
        lines.append(
            f"| {Path(s['run']).name} | {s['physics']} | {s['start']} | {s['outcome']} | "
            f"{s['force_step1'][0]:.1f} / {s['force_step1'][1]:.1f} | "
            f"{s['force_median_held'][0]:.1f} / {s['force_median_held'][1]:.1f} | "
            f"{s['force_min_held'][0]:.1f} / {s['force_min_held'][1]:.1f} |"
        )
    return lines


def write_trace_csv(path: str, episodes: list[dict[str, Any]]) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(TRACE_COLUMNS))
        writer.writeheader()
        for ep in episodes:
            for row in ep["rows"]:
                writer.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in row.items()})


def run_starts(args: argparse.Namespace) -> None:
    """The ``--starts`` replay: every run x physics, then the tables (stdout, ``--out``) and ``--trace-csv``."""
    starts = parse_starts(args.starts)
    overrides: dict[str, Any] = {"horizon": args.horizon} if args.horizon else {}
    if args.grip:
        overrides["grip"] = args.grip
    episodes, judged = [], {}
    for physics in [p.strip() for p in args.physics.split(",") if p.strip()]:
        for run in args.run:
            t0, c0 = time.perf_counter(), time.process_time()
            replayed = replay_starts(run, starts, physics, overrides)
            if args.grip:  # labelled apart: the judge's records are of the run's own grip
                for ep in replayed:
                    for item in (ep["summary"], *ep["rows"]):
                        item["physics"] = f"{physics}, grip {args.grip}"
            episodes += replayed
            judged[(str(run), physics)] = judged_records(run, physics)
            print(f"<!-- {run} on {physics}, starts {starts}: {time.perf_counter() - t0:.1f} s wall, "
                  f"{time.process_time() - c0:.1f} s CPU -->", flush=True)
    lines = starts_table(episodes, judged)
    print("\n".join(lines))
    if args.out:
        atomic_write(args.out, "\n".join(lines) + "\n")
    if args.trace_csv:
        write_trace_csv(args.trace_csv, episodes)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", nargs="*", default=[], help="run folders whose noise-free episode to replay "
                        "(with --starts: whose perturbed starts to replay with contact logging)")
    parser.add_argument("--starts", help="perturbed starts to replay --run from, e.g. 0,3,7 or 0-4 (init_noise=1.0; "
                        "skips the scripted probes)")
    parser.add_argument("--physics", default="reference", help="physics of the --starts replay (reference / fast, "
                        "comma-separated for several)")
    parser.add_argument("--horizon", type=int, help="control steps per --starts episode (default: the env's 200)")
    parser.add_argument("--grip", help="grip setting of the --starts replay (reference / holding; default the run's)")
    parser.add_argument("--trace-csv", help="write the per-step log of the --starts replay to this CSV file")
    parser.add_argument("--out", help="also write the --starts tables to this markdown file")
    args = parser.parse_args(argv)
    if args.starts is not None:
        if not args.run:
            parser.error("--starts needs --run RUN [RUN ...]")
        run_starts(args)
        return
    env = parallel_env()
    print("| scripted probe | steps | max height (m) | final height (m) | max tilt (rad) | max gripper dev (cm) | "
          "safety stop |")
    print("|---|---|---|---|---|---|---|")
    probes = [("lift 0.52 m (the default)", {}), ("lift 0.70 m", {"lift": 0.70})]
    probes += [(f"right arm lifts {lag * 100:.0f} cm less", {"right_lag": lag}) for lag in (0.04, 0.08, 0.12)]
    probes += [(f"wrist_1 +{w} rad/s on both arms", {"wrist_extra": w}) for w in (0.004, 0.008)]
    for label, kwargs in probes:
        r = scripted_episode(env, **kwargs)
        print(
            f"| {label} | {r['steps']} | {r['max_height']:.3f} | {r['final_height']:.3f} | {r['max_tilt']:.3f} | "
            f"{r['max_dev_cm']:.2f} | {'yes' if r['safety_stop'] else 'no'} |"
        )
    for run in args.run:
        replay(run)


if __name__ == "__main__":
    main()
