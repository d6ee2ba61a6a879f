"""Same policy, same episode: the outputs of every episode loop, to check a refactor of the rollouts changed nothing.

Records, on fixed inputs, what the evaluation functions, the video recorder, the renderer and the training-time
episode log produce: ``evaluate_run`` of the shipped ``checkpoints/aen_td3`` and ``checkpoints/td3`` (nominal start
and 3 perturbed starts, every episode record with its height/tilt trajectory), the scripted lift's rollout,
``evaluate_team`` / ``rollout_team`` / ``rollout_single`` / ``evaluate_policy`` of a tiny trained team and a
centralized TD3 on the cooperative env, ``TaskMetricsCallback``'s rows (team and two-env VecEnv) and the
``episodes.csv`` / ``evaluations.json`` of tiny ``train_run`` runs, and the frames of short videos
(``record_run_video`` of both checkpoints, ``record_episode`` of the scripted lift). Wall-clock columns
(``time_s``, ``wall_s``...) and paths are left out. Record before the change, compare after::

    python benchmarks/check_same_rollout.py --write /tmp/rollout_before.json
    # ... refactor ...
    python benchmarks/check_same_rollout.py --compare /tmp/rollout_before.json    # exit status 1 on any difference

About two minutes on one core. ``--cases`` picks some. Values depend on the installed torch / numpy / SB3 and the
CPU: compare runs made on the same machine.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import tempfile
from collections.abc import Callable
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "osmesa")

import numpy as np
import torch as th

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINTS = ROOT / "checkpoints"
# wall-clock and machine-dependent entries, not results
_CLOCK = ("time_s", "wall_s", "finished_at", "started_at", "saved_at", "versions", "path", "run")


def plain(obj: Any) -> Any:
    """``obj`` as JSON values (numpy scalars/arrays to Python, dataclasses to dicts), clock and path keys dropped."""
    if is_dataclass(obj) and not isinstance(obj, type):
        obj = asdict(obj)
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items() if k not in _CLOCK}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return repr(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _frames_digest(path: Path) -> dict[str, Any]:
    import imageio.v2 as imageio

    frames = imageio.mimread(path)
    h = hashlib.sha256()
    for f in frames:
        h.update(np.ascontiguousarray(f).tobytes())
    return {"frames_read": len(frames), "sha256": h.hexdigest()[:16]}


# -- cases -------------------------------------------------------------------------------------------------------
def case_evaluate_runs(tmp: Path) -> dict[str, Any]:
    from sb3_aen.workflows import evaluate_run

    return {name: plain(evaluate_run(CHECKPOINTS / name, starts=3, out="")) for name in ("aen_td3", "td3")}


def case_scripted(tmp: Path) -> dict[str, Any]:
    from sb3_aen.envs.two_arm_lift import ScriptedLift
    from sb3_aen.workflows.run_envs import make_parallel_env
    from sb3_aen.workflows.evaluation import evaluate_policy, rollout_team

    out: dict[str, Any] = {}
    env = make_parallel_env("two_arm_lift", "mujoco", {"physics": "fast"})
    try:
        out["nominal"] = plain(rollout_team(ScriptedLift(env.model), env))
    finally:
        env.close()
    env = make_parallel_env("two_arm_lift", "mujoco", {"physics": "fast", "init_noise": 1.0})
    try:
        out["starts"] = plain(evaluate_policy(ScriptedLift(env.model), env, "team", seeds=[0, 1]))
    finally:
        env.close()
    return out


def _coop_team(shared: bool) -> Any:
    from stable_baselines3.common.noise import NormalActionNoise

    from sb3_aen.envs.cooperative import parallel_env
    from sb3_aen.multiagent import make_team

    team = make_team(parallel_env(shared_features=shared), "AENTD3", seed=0, learning_starts=100, batch_size=32,
                     action_noise=NormalActionNoise(np.zeros(1), 0.2 * np.ones(1)), policy_kwargs={"net_arch": [16]})
    team.learn(300)
    return team


def case_coop(tmp: Path) -> dict[str, Any]:
    from stable_baselines3 import TD3

    from sb3_aen.envs.cooperative import parallel_env
    from sb3_aen.multiagent import CentralizedEnv, evaluate_team
    from sb3_aen.workflows.evaluation import evaluate_policy, rollout_single, rollout_team

    out: dict[str, Any] = {}
    for shared in (True, False):
        team = _coop_team(shared)
        key = f"team_shared{int(shared)}"
        out[f"{key}/evaluate_team"] = plain(evaluate_team(team, parallel_env(shared_features=shared), n_episodes=3, seed=0))
        env = parallel_env(shared_features=shared)
        out[f"{key}/rollout_team"] = plain([rollout_team(team, env, seed=s) for s in (1, None)])
        out[f"{key}/evaluate_policy"] = plain(evaluate_policy(team, parallel_env(shared_features=shared), "team", 3, seed=0))
    model = TD3("MlpPolicy", CentralizedEnv(parallel_env()), seed=0, learning_starts=100, batch_size=32,
                policy_kwargs={"net_arch": [16]})
    model.learn(300)
    out["single/rollout_single"] = plain([rollout_single(model, CentralizedEnv(parallel_env()), seed=s) for s in (3, 4)])
    out["single/evaluate_policy"] = plain(evaluate_policy(model, CentralizedEnv(parallel_env()), "single", 3, seed=0))
    return out


def case_task_metrics(tmp: Path) -> dict[str, Any]:
    from stable_baselines3 import TD3
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_aen.callbacks import TaskMetricsCallback
    from sb3_aen.envs.cooperative import parallel_env
    from sb3_aen.multiagent import CentralizedEnv, make_team
    from sb3_aen.workflows.io import read_csv

    out: dict[str, Any] = {}
    team = make_team(parallel_env(), "AENTD3", seed=0, learning_starts=100, batch_size=32, policy_kwargs={"net_arch": [16]})
    metrics = TaskMetricsCallback(tmp / "team_episodes.csv", window=3)
    team.learn(500, callback=metrics)
    out["team/rows"] = plain(metrics.episodes)
    out["team/csv"] = plain(read_csv(tmp / "team_episodes.csv"))
    vec = DummyVecEnv([lambda: CentralizedEnv(parallel_env(horizon=37)), lambda: CentralizedEnv(parallel_env(horizon=23))])
    model = TD3("MlpPolicy", vec, seed=0, learning_starts=100, batch_size=32, policy_kwargs={"net_arch": [16]})
    metrics = TaskMetricsCallback(tmp / "vec_episodes.csv")
    model.learn(400, callback=metrics)
    out["vec/rows"] = plain(metrics.episodes)
    out["vec/csv"] = plain(read_csv(tmp / "vec_episodes.csv"))
    return out


def case_train_runs(tmp: Path) -> dict[str, Any]:
    from sb3_aen.workflows.io import read_csv, read_json
    from sb3_aen.workflows.training import train_run

    th.set_num_threads(1)
    small = {"learning_starts": 10, "batch_size": 16, "buffer_size": 1000, "policy_kwargs": {"net_arch": [16]}}
    lift = dict(env_kwargs={"horizon": 10}, model_kwargs=small)
    coop = dict(env="cooperative", model_kwargs={"learning_starts": 50, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}})
    out: dict[str, Any] = {}
    for name, algo, seed, steps, freq, kw in (
        ("lift_td3", "td3", 0, 30, 15, lift),
        ("lift_aen", "aen_td3", 1, 20, 10, lift),
        ("coop_aen", "aen_td3", 0, 200, 100, coop),
    ):
        run = train_run(algo, seed, steps, tmp / name, eval_freq=freq, **kw)
        out[f"{name}/episodes.csv"] = plain(read_csv(run / "episodes.csv"))
        out[f"{name}/evaluations.json"] = plain(read_json(run / "evaluations.json"))
    return out


def case_video(tmp: Path) -> dict[str, Any]:
    from sb3_aen.envs.two_arm_lift import ScriptedLift, record_episode
    from sb3_aen.envs.two_arm_lift import parallel_env as lift_env
    from sb3_aen.workflows.video import record_policy_video, record_run_video

    out: dict[str, Any] = {}
    for name in ("aen_td3", "td3"):
        path = tmp / f"{name}.gif"
        info = record_run_video(CHECKPOINTS / name, path, width=64, height=48, max_steps=5, frame_every=2)
        out[name] = {"info": plain(info), **_frames_digest(path)}
    env = lift_env(physics="fast", render_mode="rgb_array", render_width=48, render_height=32)
    try:
        path = tmp / "scripted.gif"
        out["record_episode"] = {"info": plain(record_episode(env, ScriptedLift(env.model), path, max_steps=3)),
                                 **_frames_digest(path)}
        path = tmp / "scripted_policy.gif"
        info = record_policy_video(env, ScriptedLift(env.model), path, frame_every=3, max_steps=4)
        out["record_policy_video"] = {"info": plain(info), **_frames_digest(path)}
    finally:
        env.close()
    return out


CASES: dict[str, Callable[[Path], dict[str, Any]]] = {
    "evaluate_runs": case_evaluate_runs,
    "scripted": case_scripted,
    "coop": case_coop,
    "task_metrics": case_task_metrics,
    "train_runs": case_train_runs,
    "video": case_video,
}


def run_cases(names: list[str]) -> dict[str, Any]:
    results = {}
    for name in names:
        with tempfile.TemporaryDirectory() as tmp:
            results[name] = CASES[name](Path(tmp))
    return results


def compare(before: dict[str, Any], after: dict[str, Any]) -> list[tuple[str, str]]:
    """(case, key) of every top-level entry of a case that differs (or is missing on one side)."""
    diffs = []
    for case, values in after.items():
        old = before.get(case, {})
        for key in sorted(set(old) | set(values)):
            if json.dumps(old.get(key), sort_keys=True) != json.dumps(values.get(key), sort_keys=True):
                diffs.append((case, key))
    return diffs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", metavar="FILE", help="record the outputs into FILE (JSON)")
    group.add_argument("--compare", metavar="FILE", help="compare against outputs recorded with --write")
    parser.add_argument("--cases", nargs="+", choices=sorted(CASES), default=list(CASES), help="cases to run (default: all)")
    args = parser.parse_args(argv)

    results = json.loads(json.dumps(run_cases(args.cases)))  # what a file would hold (tuples as lists)
    if args.write:
        from sb3_aen.common.files import atomic_write  # sb3_aen imported where used, as in the cases

        atomic_write(args.write, json.dumps(results, indent=1, sort_keys=True) + "\n")
        print("| case | entries |\n|---|---|\n" + "\n".join(f"| {c} | {len(v)} |" for c, v in results.items()))
        print(f"written to {args.write}")
        return 0
    before = json.loads(Path(args.compare).read_text())
    diffs = compare(before, results)
    print("| case | entries | result |\n|---|---|---|")
    for case, values in results.items():
        bad = [d for d in diffs if d[0] == case]
        print(f"| {case} | {len(values)} | {'same' if not bad else f'DIFFERENT ({len(bad)})'} |")
    for case, key in diffs:
        print(f"  {case} {key} differs")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
