"""Steps per second of the cooperative bar-lift (``sb3_aen.envs.cooperative``), the learning tests' env.

The learning tests and several benchmarks lean on this env being cheap next to a gradient step (tens of
thousands of steps per second: a step must cost well under the ~1 ms of an AEN-TD3 update). This measures it,
for 2 and 4 agents: ``env.step`` with constant actions, resetting at every episode end, and ``env.reset``
alone. Rates are on this process's CPU time (what one core delivers, not inflated by other load) and wall time.

Target (was a unit test's floor until issue 28 moved speed out of the test suite): >= 3000 steps/s (CPU time).

Usage (pin it: ``taskset -c 0``)::

    python benchmarks/bench_cooperative_env.py                 # ~5 s
    python benchmarks/bench_cooperative_env.py --steps 2000 --agents 2
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sb3_aen.envs.cooperative import parallel_env

TARGET_STEPS_PER_S = 3000.0


def measure(n_agents: int, steps: int, resets: int) -> dict[str, float]:
    """Step and reset rates of one env with ``n_agents`` agents (CPU-time and wall-time steps/s, reset us)."""
    env = parallel_env(n_agents=n_agents)
    env.reset(seed=0)
    act = {a: np.zeros(1, dtype=np.float32) for a in env.possible_agents}
    first = env.possible_agents[0]
    episodes = 0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(act)
        if term[first] or trunc[first]:
            episodes += 1
            env.reset()
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    reset0 = time.process_time()
    for k in range(resets):
        env.reset(seed=k)
    reset_cpu = time.process_time() - reset0
    return {
        "agents": n_agents,
        "steps": steps,
        "episodes": episodes,
        "steps_per_s_cpu": steps / max(cpu, 1e-9),
        "steps_per_s_wall": steps / max(wall, 1e-9),
        "reset_us": 1e6 * reset_cpu / max(resets, 1),
    }


def table(rows: list[dict[str, float]]) -> str:
    lines = ["| agents | steps/s (CPU time) | steps/s (wall) | reset (us, CPU) | vs target |",
             "| ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        lines.append(f"| {r['agents']} | {r['steps_per_s_cpu']:,.0f} | {r['steps_per_s_wall']:,.0f} | "
                     f"{r['reset_us']:.1f} | {r['steps_per_s_cpu'] / TARGET_STEPS_PER_S:.1f}x |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000, help="steps per agent count (default 50000)")
    parser.add_argument("--resets", type=int, default=10_000, help="resets timed alone (default 10000)")
    parser.add_argument("--agents", type=int, nargs="+", default=[2, 4], help="agent counts (default 2 4)")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.resets < 1 or any(n < 2 for n in args.agents):
        parser.error("--steps and --resets must be >= 1 and every --agents >= 2")
    rows = [measure(n, args.steps, args.resets) for n in args.agents]
    print(table(rows))
    met = all(r["steps_per_s_cpu"] >= TARGET_STEPS_PER_S for r in rows)
    print(f"\ntarget >= {TARGET_STEPS_PER_S:,.0f} steps/s (CPU time): {'met' if met else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
