"""CPU time of one gradient step of each team algorithm, on the two-arm lift with its preset's settings.

Issue 29's table puts the cost of a gradient step beside each AEN algorithm's wall time per seed. Each algorithm is
built exactly as ``sb3-aen train --algo ALGO`` builds it (``sb3_aen/presets/<algo>.yml``, the fast physics; a
real lift team: its networks, batch, ``policy_delay`` and critics), its buffers get ``--fill`` real transitions of
the preset's warm-up, and then each agent's ``model.train`` runs ``--steps`` gradient steps, timed in this
process's CPU time (not wall time: other processes on the machine stretch the wall clock, not the work done here),
interleaved over ``--repeats`` blocks so that drift of the machine hits every algorithm alike. A team step is
both agents' steps. The ratio is to AEN-TD3 measured in the same run.

    python benchmarks/bench_algorithm_step.py [--algos aen_td3 itd3 aen_sac aen_tqc aen_crossq] [--steps 200]

``--compiled`` (issue 38) also times each algorithm's ``compile_update=True`` twin, interleaved with the eager
team: a copy of the same team (same weights, buffers and optimizer states), its first two steps untimed (they
compile; wall seconds in the table), and the largest weight difference from the eager team after
``--check-steps`` steps from the same start and the same random draws. An algorithm without a compiled step
(AEN-CrossQ) shows "-".

    python benchmarks/bench_algorithm_step.py --algos aen_td3 aen_sac aen_tqc --compiled
"""

from __future__ import annotations

import argparse
import copy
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


def compiled_twin(models: dict[str, Any]) -> dict[str, Any] | None:
    """A ``compile_update=True`` copy of ``models`` (None: the algorithm has no compiled step)."""
    from sb3_aen.common.compiled_update import compile_update_problem

    model = next(iter(models.values()))
    if not hasattr(model, "_set_compile_update") or compile_update_problem(model) is not None:
        return None
    twin = {agent: copy.deepcopy(model) for agent, model in models.items()}
    for model in twin.values():
        model._set_compile_update(True)
        model._setup_compiled_update_check()
    return twin


def _weights(model: Any) -> list[th.Tensor]:
    return [p.detach() for key in ("critic", "critic_target", "actor", "actor_target", "aen", "aen_target")
            if getattr(model, key, None) is not None for p in getattr(model, key).parameters()]


def weight_difference(a: dict[str, Any], b: dict[str, Any]) -> float:
    return max(float((x - y).abs().max()) for agent in a
               for x, y in zip(_weights(a[agent]), _weights(b[agent]), strict=True))


def measure(algos: list[str], steps: int, repeats: int, fill: int, compiled: bool = False,
            check_steps: int = 50) -> tuple[dict[str, list[float]], dict[str, dict[str, Any]]]:
    """CPU seconds per team step of each variant per block (``ALGO`` eager, ``ALGO+compiled``), and for each
    compiled twin its compile time and weight difference."""
    teams = {algo: build_team(algo, fill) for algo in algos}
    notes: dict[str, dict[str, Any]] = {}
    if compiled:
        for algo in algos:
            twin = compiled_twin(teams[algo])
            if twin is None:
                continue
            eager_copy = {agent: copy.deepcopy(model) for agent, model in teams[algo].items()}
            compile_s = 0.0
            for agent, model in twin.items():  # per agent: the same steps from the same random state
                np.random.seed(7), th.manual_seed(7)
                t0 = time.perf_counter()
                model.train(gradient_steps=2, batch_size=model.batch_size)  # these compile (critic-only, full)
                compile_s += time.perf_counter() - t0
                model.train(gradient_steps=check_steps, batch_size=model.batch_size)
                np.random.seed(7), th.manual_seed(7)
                eager_copy[agent].train(gradient_steps=2 + check_steps, batch_size=model.batch_size)
            diff = weight_difference(eager_copy, twin)
            teams[f"{algo}+compiled"] = twin
            notes[algo] = {"compile_s": compile_s, "weight_diff": diff}
    for models in teams.values():  # one untimed block each: first-call allocations and Adam's state
        cpu_s_per_step(models, 20)
    times: dict[str, list[float]] = {name: [] for name in teams}
    for _ in range(repeats):
        for name, models in teams.items():
            times[name].append(cpu_s_per_step(models, steps))
    return times, notes


def table(times: dict[str, list[float]]) -> str:
    from sb3_aen import registry

    med = {algo: float(np.median(v)) for algo, v in times.items() if "+" not in algo}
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


def compiled_table(times: dict[str, list[float]], notes: dict[str, dict[str, Any]], check_steps: int) -> str:
    from sb3_aen import registry

    lines = [
        f"| algorithm | eager team step, CPU ms | compiled, CPU ms | compiled / eager | compile (wall s) | "
        f"weights after {check_steps} steps, max difference from eager |",
        "|---|---|---|---|---|---|",
    ]
    for algo in (name for name in times if "+" not in name):
        eager = float(np.median(times[algo]))
        if algo not in notes:
            lines.append(f"| {registry.get(algo).label} | {eager * 1e3:.1f} | - | - | - | - |")
            continue
        fast = float(np.median(times[f"{algo}+compiled"]))
        lines.append(f"| {registry.get(algo).label} | {eager * 1e3:.1f} | {fast * 1e3:.1f} | {fast / eager:.2f} | "
                     f"{notes[algo]['compile_s']:.0f} | {notes[algo]['weight_diff']:.1e} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    default = [a for a in TEAM_ALGOS if a not in CONTRIB or importlib.util.find_spec("sb3_contrib") is not None]
    parser.add_argument("--algos", nargs="+", default=default, choices=TEAM_ALGOS)
    parser.add_argument("--steps", type=int, default=200, help="team gradient steps per timed block")
    parser.add_argument("--repeats", type=int, default=5, help="timed blocks per algorithm (median)")
    parser.add_argument("--fill", type=int, default=600, help="warm-up transitions in each buffer (>= the batch)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--compiled", action="store_true", help="also time each algorithm's compile_update=True twin")
    parser.add_argument("--check-steps", type=int, default=50, help="--compiled: steps before the weights are compared")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.repeats < 1 or args.check_steps < 1:
        parser.error("--steps, --repeats and --check-steps must be >= 1")
    th.set_num_threads(args.threads)
    times, notes = measure(args.algos, args.steps, args.repeats, args.fill, args.compiled, args.check_steps)
    print(f"two-arm lift presets, fast physics; {args.steps} team steps x {args.repeats} blocks, "
          f"{args.threads} torch thread(s), CPU time")
    print(table(times))
    if args.compiled:
        print()
        print(compiled_table(times, notes, args.check_steps))


if __name__ == "__main__":
    main()
