"""Issue 26's figures: this checkout against an older commit, side by side in one run on one pinned core.

Each round runs, for the baseline tree and for this one in turn (interleaved, so drift of the machine hits both
alike), one fresh process that imports ``sb3_aen`` from that tree and measures:

- the **gradient step** (CPU ms, median of ``--repeats`` blocks of ``--steps``) of SB3's TD3, ``sb3_aen.TD3``,
  AEN-TD3, ITD3 and AEN-SAC on the lift agent's sizes (``bench_update.py``: x of 12, a^i and a^o of 3,
  [128, 128], batch 256, one torch thread, a pre-filled buffer);
- the **team learning loop** (env steps/s, CPU and wall): an AEN-TD3 team from the committed preset on the
  fast physics (``bench_env.py --learning``'s ``learning_rate``), ``--learning-steps`` steps after a 200-step
  warm-up.

SBX (SB3 in JAX), when installed, is timed on the same sizes as the outside anchor; it is not a dependency.

    git worktree add ../speed_base <old commit>
    taskset -c 0 python benchmarks/bench_speedup.py --baseline ../speed_base [--rounds 3]

A 50k study seed's wall time follows from the loop rate (50k / steps per s, plus ~5 % of evaluations).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve()
ROOT = HERE.parents[1]
LEARNERS = ("sb3_td3", "sb3_aen_td3", "aen_td3", "itd3", "aen_sac")
LABELS = {"sb3_td3": "SB3 TD3", "sb3_aen_td3": "sb3_aen.TD3", "aen_td3": "AEN-TD3", "itd3": "ITD3", "aen_sac": "AEN-SAC",
          "sbx_td3": "SBX TD3"}


# -- the probe: runs in a child process whose sys.path starts with the tree under test ------------------------------
def _build(name: str):  # type: ignore[no-untyped-def]
    import gymnasium as gym
    from gymnasium import spaces
    from stable_baselines3 import TD3 as SB3TD3
    from stable_baselines3.common.logger import configure

    import sb3_aen

    class AgentView(gym.Env):
        observation_space = spaces.Box(-np.pi, np.pi, shape=(12,), dtype=np.float32)
        action_space = spaces.Box(-0.04, 0.04, shape=(3,), dtype=np.float32)

        def reset(self, *, seed=None, options=None):  # type: ignore[no-untyped-def]
            return np.zeros(12, dtype=np.float32), {}

        def step(self, action):  # type: ignore[no-untyped-def]
            return np.zeros(12, dtype=np.float32), 0.0, False, False, {}

    common = dict(batch_size=256, policy_kwargs=dict(net_arch=[128, 128]), seed=0, device="cpu", buffer_size=20_000)
    aen = dict(observation_layout=sb3_aen.ObservationLayout(own=(0, 6), partners=[(6, 12)]),
               partner_action_space=spaces.Box(-0.04, 0.04, shape=(3,), dtype=np.float32))
    if name == "sb3_td3":
        model = SB3TD3("MlpPolicy", AgentView(), **common)
    elif name == "sb3_aen_td3":
        model = sb3_aen.TD3("MlpPolicy", AgentView(), **common)
    elif name == "aen_sac":
        model = sb3_aen.AENSAC("MlpPolicy", AgentView(), **aen, **common)
    else:
        model = sb3_aen.AENTD3("MlpPolicy", AgentView(), independent=(name == "itd3"), **aen, **common)
    model.set_logger(configure(None, [""]))
    rng = np.random.default_rng(0)
    buf, n = model.replay_buffer, 10_000
    buf.observations[:n] = rng.uniform(-1, 1, (n, 1, 12))
    buf.next_observations[:n] = rng.uniform(-1, 1, (n, 1, 12))
    buf.actions[:n] = rng.uniform(-1, 1, (n, 1, 3))
    buf.rewards[:n] = rng.normal(size=(n, 1))
    if hasattr(buf, "partner_actions"):
        buf.partner_actions[:n] = rng.uniform(-1, 1, (n, 1, 3))
    buf.pos = n
    return model


def _gradient_step_ms(model, steps: int, repeats: int) -> float:  # type: ignore[no-untyped-def]
    model.train(gradient_steps=20, batch_size=model.batch_size)  # warm-up
    blocks = []
    for _ in range(repeats):
        t0 = time.process_time()
        model.train(gradient_steps=steps, batch_size=model.batch_size)
        blocks.append((time.process_time() - t0) / steps * 1e3)
    return float(np.median(blocks))


def _sbx_step_ms(steps: int, repeats: int) -> float | None:
    try:
        import sbx
    except ImportError:
        return None
    # SBX keeps its buffer and update inside jitted functions; it is timed through its own learn() loop on a
    # trivial env, minus the env and collection cost measured with learning off.
    import gymnasium as gym
    from gymnasium import spaces

    class AgentView(gym.Env):
        observation_space = spaces.Box(-np.pi, np.pi, shape=(12,), dtype=np.float32)
        action_space = spaces.Box(-0.04, 0.04, shape=(3,), dtype=np.float32)

        def reset(self, *, seed=None, options=None):  # type: ignore[no-untyped-def]
            return np.zeros(12, dtype=np.float32), {}

        def step(self, action):  # type: ignore[no-untyped-def]
            return np.zeros(12, dtype=np.float32), 0.0, False, False, {}

    def run(learning_starts: int) -> float:
        model = sbx.TD3("MlpPolicy", AgentView(), batch_size=256, policy_kwargs=dict(net_arch=[128, 128]), seed=0,
                        learning_starts=learning_starts)
        model.learn(300)  # compile
        t0 = time.process_time()
        model.learn(steps, reset_num_timesteps=False)
        return (time.process_time() - t0) / steps * 1e3

    return float(np.median([run(300) - run(10**9) for _ in range(repeats)]))


def probe(steps: int, repeats: int, learning_steps: int) -> dict[str, float | str]:
    import torch as th

    import sb3_aen

    th.set_num_threads(1)
    out: dict[str, float | str] = {"sb3_aen": sb3_aen.__file__}
    for name in LEARNERS:
        out[f"{name}_ms"] = _gradient_step_ms(_build(name), steps, repeats)
    sbx_ms = _sbx_step_ms(steps, repeats)
    if sbx_ms is not None:
        out["sbx_td3_ms"] = sbx_ms
    if learning_steps:
        sys.path.insert(0, str(ROOT / "benchmarks"))  # bench_env of the tree that runs this probe (this file's)
        from bench_env import learning_rate

        rates = learning_rate("fast", "reference", learning_starts=200, steps=learning_steps)
        out["loop_cpu"], out["loop_wall"] = rates["learn_cpu"], rates["learn_wall"]
    return out


# -- the driver -------------------------------------------------------------------------------------------------------
def _run_probe(tree: Path, args: argparse.Namespace) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(tree), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa")}
    cmd = [sys.executable, str(HERE), "--probe", "--steps", str(args.steps), "--repeats", str(args.repeats),
           "--learning-steps", str(args.learning_steps)]
    # cwd outside both trees, so that only PYTHONPATH decides which sb3_aen is imported
    done = subprocess.run(cmd, env=env, cwd="/", capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"probe of {tree} failed:\n{done.stderr[-3000:]}")
    line = [x for x in done.stdout.splitlines() if x.startswith("{")][-1]
    result = json.loads(line)
    imported = Path(result.pop("sb3_aen")).resolve()
    if tree not in imported.parents:
        raise SystemExit(f"the probe of {tree} imported sb3_aen from {imported}: install neither tree over the other")
    return result


def _check_tree(tree: Path) -> None:
    if not (tree / "sb3_aen" / "__init__.py").is_file():
        raise SystemExit(f"{tree} is not an sb3-aen checkout (no sb3_aen/__init__.py)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline", type=Path, help="an sb3-aen checkout (git worktree) of the commit to compare with")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds (each: baseline, then this tree)")
    parser.add_argument("--steps", type=int, default=200, help="gradient steps per timed block")
    parser.add_argument("--repeats", type=int, default=3, help="timed blocks per learner per round (median)")
    parser.add_argument("--learning-steps", type=int, default=600, help="team loop steps timed (0: skip the loop)")
    parser.add_argument("--json", type=Path, help="also write the per-round figures here")
    parser.add_argument("--probe", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.probe:
        print(json.dumps(probe(args.steps, args.repeats, args.learning_steps)))
        return 0
    if args.baseline is None:
        parser.error("--baseline is required (a worktree of the commit to compare with)")
    if min(args.rounds, args.steps, args.repeats) < 1 or args.learning_steps < 0:
        parser.error("--rounds, --steps and --repeats must be >= 1, --learning-steps >= 0")
    trees = {"baseline": args.baseline.resolve(), "this": ROOT}
    for tree in trees.values():
        _check_tree(tree)
    rounds: dict[str, list[dict[str, float]]] = {k: [] for k in trees}
    for r in range(args.rounds):
        for name, tree in trees.items():
            rounds[name].append(_run_probe(tree, args))
            print(f"round {r + 1}/{args.rounds} {name}: done", file=sys.stderr, flush=True)
    med = {name: {k: float(np.median([x[k] for x in rs])) for k in rs[0]} for name, rs in rounds.items()}
    _print_tables(args, trees, med["baseline"], med["this"])
    if args.json:
        args.json.write_text(json.dumps({"trees": {k: str(v) for k, v in trees.items()}, "rounds": rounds,
                                         "medians": med}, indent=1))
    return 0


def _print_tables(args: argparse.Namespace, trees: dict[str, Path], base: dict[str, float], this: dict[str, float]) -> None:
    print(f"rounds={args.rounds} steps={args.steps} repeats={args.repeats} learning_steps={args.learning_steps}; "
          f"baseline {trees['baseline']}; medians over rounds")
    print("| gradient step (CPU ms) | baseline | this | this / baseline | this / SB3 TD3 (same run) |")
    print("|---|---:|---:|---:|---:|")
    for name in (*LEARNERS, "sbx_td3"):
        key = f"{name}_ms"
        if key not in this:
            continue
        b = base.get(key, float("nan"))
        print(f"| {LABELS[name]} | {b:.2f} | {this[key]:.2f} | {this[key] / b:.2f}x | {this[key] / this['sb3_td3_ms']:.2f}x |")
    if "sbx_td3_ms" not in this:
        print("SBX not installed: its anchor row is skipped (pip install sbx-rl to add it)")
    if args.learning_steps:
        print()
        print("| AEN-TD3 team loop, fast physics | baseline | this | this / baseline | 50k steps at this rate (min) |")
        print("|---|---:|---:|---:|---:|")
        for key, label in (("loop_cpu", "env steps/s (CPU)"), ("loop_wall", "env steps/s (wall)")):
            print(f"| {label} | {base[key]:.1f} | {this[key]:.1f} | {this[key] / base[key]:.2f}x "
                  f"| {50_000 / this[key] / 60:.0f} (baseline {50_000 / base[key] / 60:.0f}) |")


if __name__ == "__main__":
    raise SystemExit(main())
