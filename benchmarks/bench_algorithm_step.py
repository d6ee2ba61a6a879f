"""CPU time of one gradient step of each team algorithm, on the two-arm lift with its preset's settings.

Issue 29's table puts the cost of a gradient step beside each AEN algorithm's wall time per seed. Each algorithm is
built exactly as ``sb3-aen train --algo ALGO`` builds it (``sb3_aen/presets/<algo>.yml``, the fast physics; a
real lift team: its networks, batch, ``policy_delay`` and critics), its buffers get ``--fill`` real transitions of
the preset's warm-up, and then each agent's ``model.train`` runs ``--steps`` gradient steps, timed in this
process's CPU time (not wall time: other processes on the machine stretch the wall clock, not the work done here),
interleaved over ``--repeats`` blocks so that drift of the machine hits every algorithm alike. A team step is
both agents' steps. The ratio is to AEN-TD3 measured in the same run.

    python benchmarks/bench_algorithm_step.py [--algos aen_td3 itd3 aen_sac aen_tqc aen_crossq] [--steps 200]
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from typing import Any

import numpy as np
import torch as th

TEAM_ALGOS = ("aen_td3", "itd3", "aen_sac", "aen_tqc", "aen_crossq")
CONTRIB = ("aen_tqc", "aen_crossq")


def build_team(algo: str, fill: int, seed: int = 0) -> dict[str, Any]:
    """``{agent: model}`` of a lift team built from ``algo``'s preset, each buffer holding ``fill`` transitions."""
    from sb3_aen.workflows.training import build_model, resolve_run_config

    cfg = resolve_run_config(algo, "two_arm_lift", overrides={"learning_starts": fill, "env_kwargs.physics": "fast"})
    team, _env = build_model(cfg, "two_arm_lift", "mujoco", seed=seed)
    team.learn(fill)  # warm-up actions only (learning_starts = fill): no gradient step yet
    for model in team.models.values():
        if model.replay_buffer.size() < model.batch_size:
            raise SystemExit(f"--fill {fill}: {algo}'s buffers hold fewer transitions than its batch ({model.batch_size})")
    return dict(team.models)


def cpu_s_per_step(models: dict[str, Any], steps: int) -> float:
    """CPU seconds of one team gradient step (every agent's ``train`` for one step), averaged over ``steps``."""
    t0 = time.process_time()
    for model in models.values():
        model.train(gradient_steps=steps, batch_size=model.batch_size)
    return (time.process_time() - t0) / steps


def measure(algos: list[str], steps: int, repeats: int, fill: int) -> dict[str, list[float]]:
    teams = {algo: build_team(algo, fill) for algo in algos}
    for models in teams.values():  # one untimed block each: first-call allocations and Adam's state
        cpu_s_per_step(models, 20)
    times: dict[str, list[float]] = {algo: [] for algo in algos}
    for _ in range(repeats):
        for algo, models in teams.items():
            times[algo].append(cpu_s_per_step(models, steps))
    return times


def table(times: dict[str, list[float]]) -> str:
    from sb3_aen import registry

    med = {algo: float(np.median(v)) for algo, v in times.items()}
    base = med.get("aen_td3")
    lines = [
        "| algorithm | team gradient step, CPU ms (median) | min - max over blocks | per agent (ms) | / AEN-TD3 |",
        "|---|---|---|---|---|",
    ]
    for algo, t in med.items():
        ratio = f"{t / base:.2f}" if base else "-"
        lines.append(f"| {registry.get(algo).label} | {t * 1e3:.1f} | {min(times[algo]) * 1e3:.1f} - "
                     f"{max(times[algo]) * 1e3:.1f} | {t * 1e3 / 2:.1f} | {ratio} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    default = [a for a in TEAM_ALGOS if a not in CONTRIB or importlib.util.find_spec("sb3_contrib") is not None]
    parser.add_argument("--algos", nargs="+", default=default, choices=TEAM_ALGOS)
    parser.add_argument("--steps", type=int, default=200, help="team gradient steps per timed block")
    parser.add_argument("--repeats", type=int, default=5, help="timed blocks per algorithm (median)")
    parser.add_argument("--fill", type=int, default=600, help="warm-up transitions in each buffer (>= the batch)")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        parser.error("--steps and --repeats must be >= 1")
    th.set_num_threads(args.threads)
    times = measure(args.algos, args.steps, args.repeats, args.fill)
    print(f"two-arm lift presets, fast physics; {args.steps} team steps x {args.repeats} blocks, "
          f"{args.threads} torch thread(s), CPU time")
    print(table(times))


if __name__ == "__main__":
    main()
