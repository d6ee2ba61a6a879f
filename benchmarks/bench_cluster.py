"""Wall time of one small study: local ``sb3-aen seeds --jobs 1`` against Ray workers (issue 17, docs/cluster.md).

The same study (default: 4 seeds of AEN-TD3 on the cooperative bar-lift) runs twice through
:func:`sb3_aen.workflows.seeds.run_seeds`: once as local processes one at a time (``--jobs 1``), once as Ray tasks
on a Ray started here with ``--workers`` CPUs (or on the cluster at ``--ray ADDRESS``). It prints a markdown table
(wall time of each, the speed-up, Ray's start-up time apart) and checks that every seed's evaluations are the
same both ways.

    python benchmarks/bench_cluster.py                          # 4 seeds x 3000 steps, 2 Ray workers
    python benchmarks/bench_cluster.py --seeds 0-1 --timesteps 200 --out /tmp/bench_cluster   # a quick check
    python benchmarks/bench_cluster.py --ray HEAD:6379 --out /shared/bench_cluster           # on a cluster
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

from sb3_aen.workflows.seeds import parse_seeds, run_seeds, seed_dir

# the bar-lift's small nets and a short warm-up: seconds per thousand steps, so that the study is mostly training
SMALL = ["learning_starts=200", "policy_kwargs=dict(net_arch=[64, 64])"]


def _evaluations(run: Path) -> list:
    return json.loads((run / "evaluations.json").read_text())["evaluations"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", default="aen_td3", choices=("aen_td3", "td3", "itd3"))
    parser.add_argument("--seeds", default="0-3")
    parser.add_argument("--timesteps", type=int, default=3000)
    parser.add_argument("--eval-freq", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2, help="CPUs of the Ray started here (default 2)")
    parser.add_argument("--ray", default=None, metavar="ADDRESS", help="use this Ray cluster instead of starting one")
    parser.add_argument("--out", default=None, help="where the two studies go (default: a temporary folder, removed)")
    parser.add_argument("--set", nargs="*", default=SMALL, metavar="KEY=VALUE", help=f"overrides (default {SMALL})")
    args = parser.parse_args(argv)
    seeds = parse_seeds(args.seeds)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_cluster_"))
    for sub in ("local", "ray"):
        if (out / sub).exists():
            parser.error(f"{out / sub} exists; choose another --out")
    study = dict(timesteps=args.timesteps, eval_freq=args.eval_freq, env="cooperative", overrides=args.set, verbose=0)

    t0 = time.perf_counter()
    local = run_seeds(args.algo, seeds, out / "local", jobs=1, **study)
    local_s = time.perf_counter() - t0

    if not args.ray:
        # a Ray of this machine alone: it then listens on the loopback interface only (read when ray is imported)
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray

    t0 = time.perf_counter()
    if args.ray:
        ray.init(address=args.ray)
    else:
        ray.init(address="local", num_cpus=args.workers, include_dashboard=False, log_to_driver=False)
    start_s = time.perf_counter() - t0
    cpus = ray.cluster_resources().get("CPU", 0.0)
    try:
        t0 = time.perf_counter()
        remote = run_seeds(args.algo, seeds, out / "ray", ray=True, **study)
        ray_s = time.perf_counter() - t0
    finally:
        ray.shutdown()

    same = all(
        _evaluations(seed_dir(out / "local", args.algo, s)) == _evaluations(seed_dir(out / "ray", args.algo, s)) for s in seeds
    )
    ok = local["complete"] == remote["complete"] == len(seeds)
    where = args.ray or f"{args.workers} workers started here"
    print(f"\n{len(seeds)} seeds of {args.algo} on the cooperative bar-lift, {args.timesteps} steps each "
          f"({platform.node()}, {os.cpu_count()} cores, Python {platform.python_version()}):\n")
    print("| run | CPUs | wall time (s) | speed-up |")
    print("|---|---|---|---|")
    print(f"| `sb3-aen seeds --jobs 1` (local processes) | 1 | {local_s:.1f} | 1.00x |")
    print(f"| `sb3-aen seeds --ray` ({where}) | {cpus:g} | {ray_s:.1f} | {local_s / ray_s:.2f}x |")
    print(f"\nRay start-up (not in the wall time above): {start_s:.1f} s. "
          f"Per-seed evaluations identical: {'yes' if same else 'NO'}; all seeds complete: {'yes' if ok else 'NO'}.")
    if not args.out:
        shutil.rmtree(out, ignore_errors=True)
    return 0 if same and ok else 1


if __name__ == "__main__":
    sys.exit(main())
