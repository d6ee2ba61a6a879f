"""Peak handle force against the gripper-distance deviation |d_t - d_0|: what do delta = 0.02 / 0.015 / 0.01 bound?

The paper sets delta = 0.02 m because the constraint "effectively restricted the end-effector's three-dimensional
linear force to below 30 N". This probe runs, on the reference physics with the safety stop off (delta = 1.0), so
that the deviation can grow past every limit:

- the scripted lift (nominal start);
- squeeze probes: both arms drive their grippers toward each other (elbow in, wrist_1 back) at several speeds;
- pull-apart probes: the same motion reversed;
- the run folders given with ``--run`` (their noise-free episode from the nominal start, at their own delta);

and records, per control step, ``handle_force_max`` (the larger of the two grippers' net force on the pot, N,
``infos["handle_force_max"]``) and ``gripper_dist_dev``. The table gives, per delta, the largest force seen in a
step whose deviation stayed within that delta (what the safety limit lets through), per source.

    python benchmarks/probe_handle_force.py
    python benchmarks/probe_handle_force.py --run checkpoints/aen_td3 checkpoints/td3 --out docs/results/handle_force.md
"""

from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("MUJOCO_GL", "osmesa")

import numpy as np

from sb3_aen.common.files import atomic_path
from sb3_aen.envs.two_arm_lift import ScriptedLift, parallel_env

DELTAS = (0.01, 0.015, 0.02)
SPEEDS = (0.01, 0.02, 0.04)  # rad/s on elbow and wrist_1 (the action bound is 0.04)


def probe_steps(env, policy, steps: int) -> list[tuple[float, float]]:
    """(deviation m, handle_force_max N) per step of one episode of ``policy(obs)``."""
    obs, _ = env.reset()
    if hasattr(policy, "reset"):
        policy.reset()
    out = []
    for _ in range(steps):
        if not env.agents:
            break
        obs, _, _, _, infos = env.step(policy(obs))
        out.append((float(infos["left"]["gripper_dist_dev"]), float(infos["left"]["handle_force_max"])))
    return out


def constant(action):
    a = np.asarray(action, dtype=float)
    return lambda obs: {agent: a for agent in ("left", "right")}


def run_policy_steps(run_dir: str) -> list[tuple[float, float]]:
    """A run's noise-free episode (nominal start, reference physics, the run's own delta: the policies observe
    ``gap = (d_t - d_0) / delta``, so another delta would change what they see) through the evaluation code."""
    from sb3_aen.workflows.evaluation import load_run_policy, make_eval_env, run_env_kwargs
    from sb3_aen.workflows.runs import read_run

    run = read_run(run_dir)
    backend, kwargs = run_env_kwargs(run, physics="reference")
    env = make_eval_env(run, backend, kwargs)
    policy = load_run_policy(run, env)
    out = []
    if run.kind == "team":
        obs, _ = env.reset(seed=0)
        shared_on = getattr(policy, "uses_shared_features", False)
        while env.agents:
            shared = np.asarray(env.shared_observation(), dtype=np.float32) if shared_on else None
            obs, _, _, _, infos = env.step(policy.predict(obs, deterministic=True, shared_obs=shared))
            out.append((float(infos["left"]["gripper_dist_dev"]), float(infos["left"]["handle_force_max"])))
    else:
        obs, _ = env.reset(seed=0)
        done = False
        while not done:
            action, _ = policy.predict(obs, deterministic=True)
            obs, _, term, trunc, info = env.step(action)
            out.append((float(info["gripper_dist_dev"]), float(info["handle_force_max"])))
            done = term or trunc
    env.close()
    return out


def table(rows: dict[str, list[tuple[float, float]]]) -> str:
    head = "| source | steps | max deviation (mm) | peak force (N) | " + " | ".join(
        f"peak force with dev <= {d * 100:g} cm (N)" for d in DELTAS) + " |"
    lines = [head, "|---|---|---|---|" + "---|" * len(DELTAS)]
    for name, steps in rows.items():
        dev = np.array([s[0] for s in steps])
        force = np.array([s[1] for s in steps])
        cells = []
        for d in DELTAS:
            inside = force[dev <= d]
            cells.append("-" if not len(inside) else f"{inside.max():.1f}")
        lines.append(f"| {name} | {len(steps)} | {1000 * dev.max():.1f} | {force.max():.1f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", nargs="*", default=[], help="run folders whose noise-free episode to add")
    parser.add_argument("--probe-steps", type=int, default=30, help="control steps per squeeze / pull-apart probe")
    parser.add_argument("--out", help="also write the table (and the command) to this markdown file")
    args = parser.parse_args(argv)
    env = parallel_env(delta=1.0)  # no safety stop: the deviation may pass every limit
    rows: dict[str, list[tuple[float, float]]] = {
        "scripted lift": probe_steps(env, ScriptedLift(env.model), env.config.horizon),
        "holding still": probe_steps(env, constant([0.0, 0.0, 0.0]), args.probe_steps),
    }
    for v in SPEEDS:
        rows[f"squeeze {v:g} rad/s"] = probe_steps(env, constant([0.0, v, -v]), args.probe_steps)
        rows[f"pull apart {v:g} rad/s"] = probe_steps(env, constant([0.0, -v, v]), args.probe_steps)
    for run in args.run:
        rows[f"run {run}"] = run_policy_steps(run)
    text = table(rows)
    print(text)
    if args.out:
        command = "python benchmarks/probe_handle_force.py " + " ".join(argv if argv is not None else sys.argv[1:])
        with atomic_path(args.out) as tmp, open(tmp, "w") as f:
            f.write(f"# Peak handle force against the gripper-distance deviation\n\n`{command.strip()}`\n\n{text}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
