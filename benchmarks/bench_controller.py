"""Per-tick compute time and loop jitter of the standalone 20 Hz controller.

Two measurements, printed as one table (microseconds unless noted):

1. **Components, tight loop**: ``--samples`` repetitions of each part of a tick, back to back:
   policy inference (onnxruntime, one observation), interpolation step, safety filter, and a whole
   tick's compute without I/O (state -> policy every 5th tick -> interpolate -> filter -> command).
2. **Real-time loop**: the actual :class:`sb3_aen.deploy.ControlLoop` at 20 Hz on the wall clock
   for ``--ticks`` ticks against a kinematic (no physics) backend: per-tick compute as the loop
   measures it, and jitter = how late each tick woke up after its scheduled time.

Policies: the paper's networks with fresh weights (timing does not depend on the values): the
decentralized team (two AEN-TD3 actors, 128x128, each reading its 6 own joints out of 12) and the
centralized TD3 actor (256x256, 12 -> 6). Or ``--export-dir DIR`` for an existing export (then torch
is not needed at all).

Targets (issue 6): p99 compute < 1 ms, p99 jitter < 2 ms, on an idle core. Pin with ``--cpu N``;
``--fifo PRIO`` runs under real-time scheduling, as a controller on a shared host should.

    python benchmarks/bench_controller.py --ticks 1200 --samples 20000 --cpu 1 --fifo 50
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from sb3_aen.deploy import ControlLoop, Interpolator, KinematicBackend, LoopConfig, SafetyFilter, TeamPolicy
from sb3_aen.deploy.loop import percentiles

Q0 = [-0.337, -1.430, 2.397, -2.538, -1.571, -0.337]


def make_exports(folder: Path) -> dict[str, Path]:
    """Export the paper's two policy shapes with fresh weights (needs torch + SB3)."""
    import gymnasium as gym
    import torch as th
    from gymnasium import spaces
    from stable_baselines3 import TD3

    from sb3_aen import AENTD3
    from sb3_aen.common.layout import ObservationLayout
    from sb3_aen.export import export_policy, export_team

    th.set_num_threads(1)

    class View(gym.Env):
        def __init__(self, act_dim):
            self.observation_space = spaces.Box(-6.3, 6.3, shape=(12,), dtype=np.float32)
            self.action_space = spaces.Box(-0.04, 0.04, shape=(act_dim,), dtype=np.float32)

        def reset(self, *, seed=None, options=None):
            return np.zeros(12, np.float32), {}

        def step(self, action):
            return np.zeros(12, np.float32), 0.0, False, True, {}

    team = {a: AENTD3("MlpPolicy", View(3), observation_layout=ObservationLayout.consecutive(6, [6]),
                      partner_action_space=spaces.Box(-0.04, 0.04, shape=(3,), dtype=np.float32),
                      policy_kwargs=dict(net_arch=[128, 128]), seed=i, device="cpu")
            for i, a in enumerate(("left", "right"))}
    central = TD3("MlpPolicy", View(6), policy_kwargs=dict(net_arch=[256, 256]), seed=0, device="cpu")
    return {
        "AEN-TD3 team (2 x 128x128)": export_team(team, folder / "team", fields="two_arm_lift"),
        "TD3 centralized (256x256)": export_policy(central, folder / "central", name="team",
                                                   observation_fields="two_arm_lift"),
    }


def components(policy: TeamPolicy, samples: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    n = policy.size
    signals = {"left.q": np.array(Q0), "right.q": np.array(Q0)}
    interp = Interpolator(n, policy.policy_rate_hz, 20.0)
    safety = SafetyFilter(n)
    q = np.array(Q0)[[1, 2, 3, 1, 2, 3]]
    out = {k: np.empty(samples) for k in ("policy", "interp", "safety", "tick")}
    perf = time.perf_counter
    for i in range(samples):
        signals["left.q"] = signals["left.q"] + rng.normal(0, 1e-3, 6)
        t0 = perf()
        a = policy(signals)
        t1 = perf()
        if interp.needs_action:
            interp.push(np.clip(a, -0.04, 0.04))
        u = interp.step()
        t2 = perf()
        safety.filter(u, q=q, gripper_dist_dev=0.001)
        t3 = perf()
        out["policy"][i], out["interp"][i], out["safety"][i] = t1 - t0, t2 - t1, t3 - t2
        # A whole tick calls the policy on one tick in five: that is what the loop's budget sees.
        out["tick"][i] = (t3 - t2) + (t2 - t1) + ((t1 - t0) if i % 5 == 0 else 0.0)
    return out


def realtime_loop(policy: TeamPolicy, ticks: int) -> dict[str, np.ndarray]:
    backend = KinematicBackend({"left": Q0, "right": Q0}, dt=0.05)
    loop = ControlLoop(backend, policy, policy.layout, Interpolator(policy.size, policy.policy_rate_hz, 20.0),
                       SafetyFilter(policy.size), LoopConfig(control_rate_hz=20.0))
    rep = loop.run(max_ticks=ticks)
    if rep.safe_stopped:
        raise RuntimeError(f"benchmark loop safe-stopped: {rep.end_reason}")
    return {"compute": np.asarray(rep.compute_s), "jitter": np.asarray(rep.jitter_s[1:]),
            "misses": np.array([rep.deadline_misses])}


def fmt(stats: dict[str, float], scale: float) -> str:
    return " | ".join(f"{stats[k] * scale:.1f}" for k in ("p50", "p99", "max"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=1200, help="real-time loop ticks at 20 Hz (1200 = 60 s)")
    parser.add_argument("--samples", type=int, default=20000, help="tight-loop repetitions per component")
    parser.add_argument("--cpu", type=int, default=None, help="pin the process to this CPU core")
    parser.add_argument("--fifo", type=int, default=None, metavar="PRIO",
                        help="run under SCHED_FIFO with this priority (needs root/CAP_SYS_NICE), as a robot controller "
                             "should; without it a busy machine preempts the loop and the p99 measures the neighbours")
    parser.add_argument("--export-dir", default=None, help="benchmark this export folder instead of fresh networks")
    args = parser.parse_args()
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    sched = "SCHED_OTHER"
    if args.fifo is not None:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.fifo))
        sched = f"SCHED_FIFO {args.fifo}"
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        exports = {Path(args.export_dir).name: Path(args.export_dir)} if args.export_dir else make_exports(Path(tmp))
        policies = {name: TeamPolicy(path) for name, path in exports.items()}
        print(f"# bench_controller: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
              f"load average {os.getloadavg()[0]:.2f} at start, pinned to {args.cpu}, {sched}")
        print(f"# {args.samples} tight-loop samples per component; {args.ticks} real-time ticks at 20 Hz\n")
        print("| policy | measurement | p50 | p99 | max |")
        print("|---|---|---|---|---|")
        for name, policy in policies.items():
            comp = components(policy, args.samples, rng)
            print(f"| {name} | policy inference (us) | {fmt(percentiles(comp['policy']), 1e6)} |")
            print(f"| {name} | interpolation step (us) | {fmt(percentiles(comp['interp']), 1e6)} |")
            print(f"| {name} | safety filter (us) | {fmt(percentiles(comp['safety']), 1e6)} |")
            print(f"| {name} | tick compute, tight loop (us) | {fmt(percentiles(comp['tick']), 1e6)} |")
        for name, policy in policies.items():
            rt = realtime_loop(policy, args.ticks)
            print(f"| {name} | 20 Hz loop: tick compute incl. backend I/O (us) | {fmt(percentiles(rt['compute']), 1e6)} |")
            print(f"| {name} | 20 Hz loop: jitter (ms) | {fmt(percentiles(rt['jitter']), 1e3)} |")
            print(f"| {name} | 20 Hz loop: deadline misses | {int(rt['misses'][0])} of {args.ticks} | | |")
        print(f"\n# load average {os.getloadavg()[0]:.2f} at end")


if __name__ == "__main__":
    main()
