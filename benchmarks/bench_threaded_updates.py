"""Do two learners' compiled gradient steps gain from two threads? (issue 38 item 2; the measured answer: not here)

A team's agents update independently, so their steps could run side by side. This measures the best case for
threads, before any Coordinator option: the two agents of an AEN-TD3 lift team (the preset, local actors,
``compile_update=True``, one torch thread), each calling its own ``train`` ``--steps`` times, one after the other
and then in two threads at once (wall clock), in ``--rounds`` interleaved rounds. Beside it, the machine's own
ceiling for two threads: a matrix product of the critic's size (batch 256, 128 units) looped in two threads
against twice in one, which releases the GIL for its whole duration.

    MUJOCO_GL=osmesa taskset -c 0,1 python benchmarks/bench_threaded_updates.py   # with two cores free

(The random draws of two threads interleave, so the updates here are not the serial ones: a timing only. An
option that kept them equal would make the draws first, in the serial order: the branch
``experiment/parallel-updates`` has one, bit-identical to serial and as slow as the figures below say.)
"""

from __future__ import annotations

import argparse
import os
import statistics
import threading
import time
from collections.abc import Callable

os.environ.setdefault("MUJOCO_GL", "osmesa")


def side_by_side(work: Callable[[int], None]) -> tuple[float, float]:
    """(wall seconds of work(0); work(1) one after the other, of the two in two threads)."""
    t0 = time.perf_counter()
    work(0)
    work(1)
    serial = time.perf_counter() - t0
    threads = [threading.Thread(target=work, args=(k,)) for k in (0, 1)]
    t0 = time.perf_counter()
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return serial, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=300, help="gradient steps per learner per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--warmup", type=int, default=300, help="team steps learned first (the compile)")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.rounds < 1 or args.warmup < 2:
        parser.error("--steps and --rounds must be >= 1, --warmup >= 2")
    import torch as th

    from sb3_aen.workflows.training import build_model, resolve_run_config

    th.set_num_threads(1)
    cfg = resolve_run_config("aen_td3", "two_arm_lift",
                             overrides={"learning_starts": min(150, args.warmup // 2), "compile_update": True},
                             env_kwargs={"physics": "fast", "init_noise": 1.0})
    team, penv = build_model(cfg, "two_arm_lift", "mujoco", 0)
    team.learn(args.warmup)
    models = list(team.models.values())
    x, w = th.randn(256, 128), th.randn(128, 128)

    def steps(k: int) -> None:
        for _ in range(args.steps):
            models[k].train(gradient_steps=1, batch_size=models[k].batch_size)

    def products(_k: int) -> None:
        for _ in range(20 * args.steps):
            th.mm(x, w)

    rows = {"two learners' compiled steps": steps, "matrix product 256x128 @ 128x128 (the machine's ceiling)": products}
    results: dict[str, list[tuple[float, float]]] = {name: [] for name in rows}
    steps(0), steps(1)  # untimed: first calls
    for _ in range(args.rounds):
        for name, work in rows.items():
            results[name].append(side_by_side(work))
    print(f"{len(os.sched_getaffinity(0))} core(s) allowed; wall seconds, median of {args.rounds} rounds")
    print("| work | one after the other (s) | two threads (s) | speed-up |")
    print("|---|---:|---:|---:|")
    for name, pairs in results.items():
        serial = statistics.median(s for s, _ in pairs)
        threaded = statistics.median(t for _, t in pairs)
        print(f"| {name} | {serial:.2f} | {threaded:.2f} | {serial / threaded:.2f} |")
    penv.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
