"""Issue 26's figures: this checkout against an older commit, side by side in one run on one pinned core.

Each round runs, for the baseline tree and for this one in turn (interleaved, so drift of the machine hits both
alike), one fresh process that imports ``sb3_aen`` from that tree and measures:

- the **gradient step** (CPU ms, median of ``--repeats`` blocks of ``--steps``) of SB3's TD3, ``sb3_aen.TD3``,
  AEN-TD3, ITD3 and AEN-SAC on the lift agent's sizes (``bench_update.py``: x of 12, a^i and a^o of 3,
  [128, 128], batch 256, one torch thread, a pre-filled buffer);
- the **team learning loop** (env steps/s, CPU and wall): an AEN-TD3 team from the committed preset on the
  fast physics (``bench_env.py --learning``'s ``learning_rate``), ``--learning-steps`` steps after a 200-step
  warm-up.

SBX (SB3 in JAX; not a dependency) is the outside anchor: ``--sbx-python`` names an interpreter of an environment
with sbx-rl installed (e.g. ``python -m venv ../sbx && ../sbx/bin/pip install torch==2.13.0 sbx-rl``), in which
each round also times SBX's TD3 and SB3's TD3 side by side on the same sizes; without it the row is skipped.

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
def _agent_view():  # type: ignore[no-untyped-def]
    """The lift agent's spaces (x of 12, a^i of 3) as a trivial gymnasium env."""
    import gymnasium as gym
    from gymnasium import spaces

    class AgentView(gym.Env):
        observation_space = spaces.Box(-np.pi, np.pi, shape=(12,), dtype=np.float32)
        action_space = spaces.Box(-0.04, 0.04, shape=(3,), dtype=np.float32)

        def reset(self, *, seed=None, options=None):  # type: ignore[no-untyped-def]
            return np.zeros(12, dtype=np.float32), {}

        def step(self, action):  # type: ignore[no-untyped-def]
            return np.zeros(12, dtype=np.float32), 0.0, False, False, {}

    return AgentView()


def _fill(model):  # type: ignore[no-untyped-def]
    """10k random transitions in the model's buffer, without stepping anything."""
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


COMMON = dict(batch_size=256, policy_kwargs=dict(net_arch=[128, 128]), seed=0, buffer_size=20_000)


def _build(name: str):  # type: ignore[no-untyped-def]
    from gymnasium import spaces
    from stable_baselines3 import TD3 as SB3TD3
    from stable_baselines3.common.logger import configure

    import sb3_aen

    common = dict(COMMON, device="cpu")
    aen = dict(observation_layout=sb3_aen.ObservationLayout(own=(0, 6), partners=[(6, 12)]),
               partner_action_space=spaces.Box(-0.04, 0.04, shape=(3,), dtype=np.float32))
    if name == "sb3_td3":
        model = SB3TD3("MlpPolicy", _agent_view(), **common)
    elif name == "sb3_aen_td3":
        model = sb3_aen.TD3("MlpPolicy", _agent_view(), **common)
    elif name == "aen_sac":
        model = sb3_aen.AENSAC("MlpPolicy", _agent_view(), **aen, **common)
    else:
        model = sb3_aen.AENTD3("MlpPolicy", _agent_view(), independent=(name == "itd3"), **aen, **common)
    model.set_logger(configure(None, [""]))
    return _fill(model)


def _gradient_step_ms(model, steps: int, repeats: int) -> float:  # type: ignore[no-untyped-def]
    model.train(gradient_steps=20, batch_size=model.batch_size)  # warm-up
    blocks = []
    for _ in range(repeats):
        t0 = time.process_time()
        model.train(gradient_steps=steps, batch_size=model.batch_size)
        blocks.append((time.process_time() - t0) / steps * 1e3)
    return float(np.median(blocks))


def probe_sbx(steps: int, repeats: int) -> dict[str, float]:
    """SBX's TD3 (SB3 in JAX, same sizes) against SB3's TD3 in one process: the outside anchor.

    SBX's ``train(n, batch)`` samples n minibatches at once and runs the n updates in one jitted call: timed at
    one step per call (as a team loop calls it) and ten. Run in an environment with sbx-rl installed.
    """
    import torch as th
    from sbx import TD3 as SBXTD3
    from stable_baselines3 import TD3 as SB3TD3
    from stable_baselines3.common.logger import configure

    th.set_num_threads(1)
    out: dict[str, float] = {}
    sb3 = _fill(SB3TD3("MlpPolicy", _agent_view(), device="cpu", **COMMON))
    sb3.set_logger(configure(None, [""]))
    out["sb3_td3_ms"] = _gradient_step_ms(sb3, steps, repeats)
    model = _fill(SBXTD3("MlpPolicy", _agent_view(), **COMMON))
    model.set_logger(configure(None, [""]))
    for per_call in (1, 10):
        model.train(per_call, 256)  # compiles this shape
        blocks = []
        for _ in range(repeats):
            t0 = time.process_time()
            for _ in range(max(1, steps // per_call)):
                model.train(per_call, 256)
            blocks.append((time.process_time() - t0) / (max(1, steps // per_call) * per_call) * 1e3)
        out[f"sbx_td3_{per_call}_ms"] = float(np.median(blocks))
    return out


def probe(steps: int, repeats: int, learning_steps: int) -> dict[str, float | str]:
    import torch as th

    import sb3_aen

    th.set_num_threads(1)
    out: dict[str, float | str] = {"sb3_aen": sb3_aen.__file__}
    for name in LEARNERS:
        out[f"{name}_ms"] = _gradient_step_ms(_build(name), steps, repeats)
    if learning_steps:
        sys.path.insert(0, str(ROOT / "benchmarks"))  # bench_env of the tree that runs this probe (this file's)
        from bench_env import learning_rate

        rates = learning_rate("fast", "reference", learning_starts=200, steps=learning_steps)
        out["loop_cpu"], out["loop_wall"] = rates["learn_cpu"], rates["learn_wall"]
    return out


# -- the driver -------------------------------------------------------------------------------------------------------
def _run_probe(tree: Path | None, args: argparse.Namespace) -> dict[str, float]:
    """One probe process: sb3_aen imported from ``tree``, or (None) the SBX anchor in ``--sbx-python``."""
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa")}
    common = ["--steps", str(args.steps), "--repeats", str(args.repeats)]
    if tree is None:
        env.pop("PYTHONPATH", None)
        done = subprocess.run([str(args.sbx_python), str(HERE), "--probe-sbx", *common], env=env, cwd="/",
                              capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise SystemExit(f"the SBX probe in {args.sbx_python} failed:\n{done.stderr[-3000:]}")
        return json.loads([x for x in done.stdout.splitlines() if x.startswith("{")][-1])
    env["PYTHONPATH"] = str(tree)
    cmd = [sys.executable, str(HERE), "--probe", *common, "--learning-steps", str(args.learning_steps)]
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
    parser.add_argument("--sbx-python", type=Path, help="python of an environment with sbx-rl: adds the SBX anchor")
    parser.add_argument("--probe", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--probe-sbx", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.probe:
        print(json.dumps(probe(args.steps, args.repeats, args.learning_steps)))
        return 0
    if args.probe_sbx:
        print(json.dumps(probe_sbx(args.steps, args.repeats)))
        return 0
    if args.baseline is None:
        parser.error("--baseline is required (a worktree of the commit to compare with)")
    if min(args.rounds, args.steps, args.repeats) < 1 or args.learning_steps < 0:
        parser.error("--rounds, --steps and --repeats must be >= 1, --learning-steps >= 0")
    trees = {"baseline": args.baseline.resolve(), "this": ROOT}
    for tree in trees.values():
        _check_tree(tree)
    probes: dict[str, Path | None] = dict(trees)
    if args.sbx_python is not None:
        probes["sbx"] = None
    rounds: dict[str, list[dict[str, float]]] = {k: [] for k in probes}
    for r in range(args.rounds):
        for name, tree in probes.items():
            rounds[name].append(_run_probe(tree, args))
            print(f"round {r + 1}/{args.rounds} {name}: done", file=sys.stderr, flush=True)
    med = {name: {k: float(np.median([x[k] for x in rs])) for k in rs[0]} for name, rs in rounds.items()}
    _print_tables(args, trees, med["baseline"], med["this"], med.get("sbx"))
    if args.json:
        # here, not at the top: the SBX probe runs this file in an environment without sb3_aen
        from sb3_aen.common.files import atomic_write

        atomic_write(args.json, json.dumps({"trees": {k: str(v) for k, v in trees.items()}, "rounds": rounds,
                                         "medians": med}, indent=1))
    return 0


def _print_tables(args: argparse.Namespace, trees: dict[str, Path], base: dict[str, float], this: dict[str, float],
                  sbx: dict[str, float] | None) -> None:
    print(f"rounds={args.rounds} steps={args.steps} repeats={args.repeats} learning_steps={args.learning_steps}; "
          f"baseline {trees['baseline']}; medians over rounds")
    print("| gradient step (CPU ms) | baseline | this | this / baseline | this / SB3 TD3 (same run) |")
    print("|---|---:|---:|---:|---:|")
    for name in LEARNERS:
        key = f"{name}_ms"
        print(f"| {LABELS[name]} | {base[key]:.2f} | {this[key]:.2f} | {this[key] / base[key]:.2f}x "
              f"| {this[key] / this['sb3_td3_ms']:.2f}x |")
    if sbx is None:
        print("SBX anchor skipped (--sbx-python names an environment with sbx-rl)")
    else:
        print()
        print("| outside anchor, same sizes (CPU ms per gradient step) | ms | / SB3 TD3 in that process |")
        print("|---|---:|---:|")
        print(f"| SB3 TD3 (SBX's environment) | {sbx['sb3_td3_ms']:.2f} | 1.00x |")
        for per_call in (1, 10):
            ms = sbx[f"sbx_td3_{per_call}_ms"]
            print(f"| SBX TD3, {per_call} step(s) per call | {ms:.2f} | {ms / sbx['sb3_td3_ms']:.2f}x |")
    if args.learning_steps:
        print()
        print("| AEN-TD3 team loop, fast physics | baseline | this | this / baseline | 50k steps at this rate (min) |")
        print("|---|---:|---:|---:|---:|")
        for key, label in (("loop_cpu", "env steps/s (CPU)"), ("loop_wall", "env steps/s (wall)")):
            print(f"| {label} | {base[key]:.1f} | {this[key]:.1f} | {this[key] / base[key]:.2f}x "
                  f"| {50_000 / this[key] / 60:.0f} (baseline {50_000 / base[key] / 60:.0f}) |")


if __name__ == "__main__":
    raise SystemExit(main())
