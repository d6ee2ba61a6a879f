"""How much arithmetic a gradient step is, and what share of this core's matrix-product rate it reaches (issue 38).

For each learner of a lift team built from its preset (``--algos``; fast physics, one torch thread, buffers filled
with the warm-up's transitions), ``torch.utils.flop_counter.FlopCounterMode`` counts the floating-point operations
of ``--steps`` gradient steps of one agent (the matrix products forward and backward; element-wise operations are
not counted, so this is the floor a step cannot go under); the same steps are then timed eagerly and, where the
learner has one, compiled (CPU time, after two untimed steps). Beside them, this core's own rate for the step's
typical product (batch x 128 by 128 x 128, one thread): the share a step reaches is its counted FLOPs per second
over that rate.

    taskset -c 0 python benchmarks/step_arithmetic.py [--algos aen_td3 aen_sac aen_tqc] [--steps 200]
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "osmesa")
sys.path.insert(0, str(Path(__file__).resolve().parent))


def matmul_rate(batch: int, width: int, repeats: int = 2000) -> float:
    """FLOP/s of ``(batch x width) @ (width x width)`` on this thread (2 batch width^2 operations each)."""
    import torch as th

    x, w = th.randn(batch, width), th.randn(width, width)
    for _ in range(50):
        th.mm(x, w)
    t0 = time.process_time()
    for _ in range(repeats):
        th.mm(x, w)
    return 2 * batch * width * width * repeats / (time.process_time() - t0)


def step_flops(model: Any, steps: int) -> float:
    """Counted FLOPs per gradient step of ``model`` (on a copy: the model itself does not move)."""
    from torch.utils.flop_counter import FlopCounterMode

    twin = copy.deepcopy(model)
    twin.compile_update = False
    with FlopCounterMode(display=False) as counter:
        twin.train(gradient_steps=steps, batch_size=twin.batch_size)
    return counter.get_total_flops() / steps


def step_seconds(model: Any, steps: int, compiled: bool) -> float | None:
    """CPU seconds per gradient step, eager or compiled (None: no compiled step for this learner)."""
    from sb3_aen.common.compiled_update import compile_update_problem

    twin = copy.deepcopy(model)
    if compiled:
        if not hasattr(twin, "_set_compile_update") or compile_update_problem(twin) is not None:
            return None
        twin._set_compile_update(True)
    twin.train(gradient_steps=2, batch_size=twin.batch_size)  # first calls: allocations, the compile
    t0 = time.process_time()
    twin.train(gradient_steps=steps, batch_size=twin.batch_size)
    return (time.process_time() - t0) / steps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=["aen_td3", "aen_sac", "aen_tqc"])
    parser.add_argument("--steps", type=int, default=200, help="gradient steps counted and timed per learner")
    parser.add_argument("--fill", type=int, default=600, help="warm-up transitions in each buffer (>= the batch)")
    args = parser.parse_args(argv)
    if args.steps < 2:
        parser.error("--steps must be >= 2 (policy_delay: a critic-only and a full step)")
    import torch as th

    from bench_algorithm_step import build_team  # this folder: the lift team as the preset builds it

    th.set_num_threads(1)
    rows = []
    for algo in args.algos:
        model = next(iter(build_team(algo, args.fill).values()))
        flops = step_flops(model, args.steps)
        rate = matmul_rate(model.batch_size, 128)
        eager, compiled = step_seconds(model, args.steps, False), step_seconds(model, args.steps, True)
        rows.append((algo, flops, rate, eager, compiled))
    print(f"one agent's gradient step on the lift (its preset), {args.steps} steps, one torch thread, CPU time")
    print("| algorithm | MFLOP per step (matrix products) | eager ms | share of the core's rate | compiled ms | "
          "share of the core's rate |")
    print("|---|---:|---:|---:|---:|---:|")
    for algo, flops, rate, eager, compiled in rows:
        def share(seconds: float | None, flops: float = flops, rate: float = rate) -> str:
            return "-" if seconds is None else f"{flops / seconds / rate:.0%}"

        print(f"| {algo} | {flops / 1e6:.1f} | {eager * 1e3:.2f} | {share(eager)} | "
              f"{'-' if compiled is None else f'{compiled * 1e3:.2f}'} | {share(compiled)} |")
    print(f"\nthe core's rate: {rows[0][2] / 1e9:.1f} GFLOP/s for (batch x 128) @ (128 x 128), one thread")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
