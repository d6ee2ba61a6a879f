"""``compile_update=True`` against the eager gradient step, side by side in one process (issue 26).

Two tables, each variant interleaved with its eager twin so drift of the machine hits both alike:

- **gradient step** (CPU ms per step, median of ``--repeats`` blocks of ``--steps``) of ``sb3_aen.TD3``, AEN-TD3
  and ITD3 on the lift agent's sizes (``bench_update.py``'s models: x of 12, a^i and a^o of 3, [128, 128],
  batch 256, one torch thread, a pre-filled buffer), with the compile time (wall seconds of the first two
  steps: a critic-only and a delayed one) and the largest weight difference from eager training after
  ``--check-steps`` steps from the same start, minibatches and noise;
- **team learning loop** (env steps/s, CPU): an AEN-TD3 team from the committed preset on the fast physics
  (``bench_env.py --learning``'s ``learning_rate``), ``--learning-steps`` steps after a 200-step warm-up, the
  first 20 learning steps untimed for both (the compiled team compiles in its first two) (``--rounds`` rounds);
- **a fused team** (``--fused-team``): both agents' steps as one ``torch.func.vmap``ped compiled program against
  the two agents' compiled steps;
- **a short study** (``--study-seeds``): AEN-TD3 teams on the cooperative env (``bench_coop_learning.py``'s
  hyperparameters, ``--study-steps`` joint steps), eager, compiled and eager with Adam ``fused=True`` (a change
  of rounding only: the control) from the same seed: the final evaluation return of each (10 fixed episodes)
  and how far the compiled team's weights ended from the eager one's. Float-order differences grow over
  training (the trajectories diverge), so "ends alike" is read off the returns against the control's spread.

    TORCHINDUCTOR_CACHE_DIR=/tmp/inductor taskset -c 0 python benchmarks/bench_compiled_update.py   # ~10 min

Inductor caches its kernels on disk (``TORCHINDUCTOR_CACHE_DIR``, default under /tmp): the first process on a
machine compiles in about a minute, later ones in seconds; both figures are in docs/benchmarks_update.md.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

HERE = Path(__file__).resolve().parent
LEARNERS = {"sb3_aen_td3": "sb3_aen.TD3", "aen_td3": "AEN-TD3", "itd3": "ITD3"}


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(name, module)
    spec.loader.exec_module(module)
    return module


def build(learner: str, net_arch: list[int], batch_size: int, compile_update: bool):
    """bench_update's model of ``learner`` (seed 0: twins start from the same weights and buffer)."""
    bench_update = _load("bench_update")
    if learner == "sb3_aen_td3":
        from sb3_aen import TD3

        bench_update.TD3 = TD3  # bench_update's "td3" is SB3's own class; ours has the option
    model = bench_update.build("td3" if learner == "sb3_aen_td3" else learner, net_arch, batch_size)
    model.compile_update = compile_update
    model._setup_compiled_update_check()
    return model


def weights(model) -> list[th.Tensor]:
    keys = ("critic", "critic_target", "actor", "actor_target", "aen", "aen_target")
    return [p.detach().clone() for key in keys if getattr(model, key, None) is not None
            for p in getattr(model, key).parameters()]


def max_weight_diff(a, b) -> float:
    return max(float((x - y).abs().max()) for x, y in zip(weights(a), weights(b), strict=True))


def cpu_ms_per_step(model, steps: int, batch_size: int) -> float:
    t0 = time.process_time()
    model.train(gradient_steps=steps, batch_size=batch_size)
    return (time.process_time() - t0) / steps * 1e3


def gradient_steps(learners: list[str], steps: int, repeats: int, check_steps: int, batch_size: int = 256,
                   net_arch: list[int] | None = None) -> list[dict[str, Any]]:
    """One row per learner: eager and compiled ms per step, their ratio, the compile time, the weight difference."""
    net_arch = net_arch or [128, 128]
    rows = []
    for learner in learners:
        eager, compiled = (build(learner, net_arch, batch_size, flag) for flag in (False, True))
        np.random.seed(1), th.manual_seed(1)
        eager.train(gradient_steps=check_steps, batch_size=batch_size)
        np.random.seed(1), th.manual_seed(1)
        t0 = time.perf_counter()
        compiled.train(gradient_steps=2, batch_size=batch_size)  # both programs compile here
        compile_s = time.perf_counter() - t0
        compiled.train(gradient_steps=check_steps - 2, batch_size=batch_size)
        diff = max_weight_diff(eager, compiled)
        times: dict[bool, list[float]] = {False: [], True: []}
        for _ in range(repeats):
            for flag, model in ((False, eager), (True, compiled)):
                times[flag].append(cpu_ms_per_step(model, steps, batch_size))
        e, c = statistics.median(times[False]), statistics.median(times[True])
        rows.append(dict(learner=learner, eager_ms=e, compiled_ms=c, ratio=c / e, compile_s=compile_s,
                         weight_diff=diff, check_steps=check_steps))
        print(f"{LEARNERS.get(learner, learner)}: eager {e:.2f} ms, compiled {c:.2f} ms ({c / e:.2f}x), "
              f"compile {compile_s:.1f} s, weights {diff:.1e} apart after {check_steps} steps", flush=True)
    return rows


def _team_of_two(batch_size: int, net_arch: list[int], compile_update: bool) -> list[Any]:
    """Two AEN-TD3 agents; the second's weights moved off the first's (a fixed draw), so they differ."""
    models = [build("aen_td3", net_arch, batch_size, compile_update) for _ in range(2)]
    g = th.Generator().manual_seed(7)
    with th.no_grad():
        for online, target in (("critic", "critic_target"), ("actor", "actor_target"), ("aen", "aen_target")):
            for p in getattr(models[1], online).parameters():
                p.add_(0.01 * th.randn(p.shape, generator=g))
            getattr(models[1], target).load_state_dict(getattr(models[1], online).state_dict())
    return models


def compile_program(fn):
    """``torch.compile`` as the library compiles its step (a name the driver's test replaces)."""
    return th.compile(fn, fullgraph=True, dynamic=False)


def _team_inputs(models: list[Any], updates: list[Any], adams: list[dict], batch_size: int) -> tuple[Any, ...]:
    """One fused step's inputs: each agent's minibatch and noise (agent 0 first, as two eager steps draw them) and
    its Adam scalars, stacked along a leading agent axis; and whether this is a delayed (actor and AEN) step."""
    from sb3_aen.common.buffers import AENReplayBufferSamples

    samples, noises, scalars, delayed = [], [], [], False
    for model, update, adam in zip(models, updates, adams, strict=True):
        model._n_updates += 1
        sample = model.replay_buffer.sample(batch_size)
        samples.append(sample)
        noises.append(sample.actions.clone().normal_(0, model.target_policy_noise))
        delayed = model._n_updates % model.policy_delay == 0
        keys = ("critic", "actor", "aen") if delayed else ("critic",)
        scalars.append({key: update._adam_scalars(*adam[key]) for key in keys})
    stacked = AENReplayBufferSamples(*(None if column[0] is None else th.stack(column)
                                       for column in zip(*samples, strict=True)))
    batch = (stacked, th.stack(noises))
    return batch, {key: th.stack([s[key] for s in scalars]) for key in scalars[0]}, delayed


def _vmapped_step(model: Any, nets: Any, config: Any) -> Any:
    """The library's step (``gradient_step.td3_step`` on ``FunctionalOps``, agent 0's loss methods) vmapped over
    the agents' stacked tensors, written back into them."""
    from torch.func import vmap

    from sb3_aen.common.compiled_update import FunctionalOps
    from sb3_aen.common.gradient_step import td3_step

    def one_agent(s, batch, scalars, delayed):
        ops = FunctionalOps(nets, config, s, scalars)
        losses = td3_step(model, ops, batch[0], batch[1], delayed)
        return ops.new, [loss for loss in losses if loss is not None]

    def apply(s, batch, scalars, delayed):
        sample_dims = type(batch[0])(*(None if value is None else 0 for value in batch[0]))  # None: no n-step fields
        new, losses = vmap(lambda si, bi, ci: one_agent(si, bi, ci, delayed), in_dims=(0, (sample_dims, 0), 0))(
            s, batch, scalars)
        for key, values in new.items():
            for tensor, value in zip(s[key], values, strict=True):
                tensor.copy_(value)
        return losses

    return apply


def fused_team(steps: int, repeats: int, check_steps: int, batch_size: int = 256,
               net_arch: list[int] | None = None) -> dict[str, Any]:
    """Issue 26's other opt-in candidate: both agents' steps as one program (``torch.func.vmap`` of the pure step
    over the agents' stacked tensors, compiled), against the two agents' compiled steps one after the other. The
    stacked tensors are the fused update's own copies (a benchmark: nothing is written back into the models)."""
    from sb3_aen.common.compiled_update import CompiledTD3Update

    net_arch = net_arch or [128, 128]
    separate, fused_models, eager = (_team_of_two(batch_size, net_arch, flag) for flag in (True, True, False))
    updates = [CompiledTD3Update(m) for m in fused_models]
    model, nets, config = fused_models[0], updates[0].modules, updates[0].config()
    gathered = [u._tensors() for u in updates]
    stacked = {key: [th.stack([g[0][key][i] for g in gathered]) for i in range(len(gathered[0][0][key]))]
               for key in gathered[0][0]}

    program = compile_program(_vmapped_step(model, nets, config))

    def fused_steps(k: int) -> None:
        with th.no_grad():
            for _ in range(k):
                program(stacked, *_team_inputs(fused_models, updates, [g[1] for g in gathered], batch_size))

    def alternate(models: list[Any], k: int) -> None:
        for _ in range(k):
            for model in models:
                model.train(gradient_steps=1, batch_size=batch_size)

    np.random.seed(1), th.manual_seed(1)
    t0 = time.perf_counter()
    fused_steps(2)
    compile_s = time.perf_counter() - t0
    fused_steps(check_steps - 2)
    np.random.seed(1), th.manual_seed(1)
    alternate(eager, check_steps)
    names = [key for key in ("critic", "critic_target", "actor", "actor_target", "aen", "aen_target")]
    diff = max(float((stacked[key][i][k] - p.detach()).abs().max()) for k, model in enumerate(eager) for key in names
               for i, p in enumerate(getattr(model, key).parameters()))
    alternate(separate, 2)  # the separate compiled steps compile (or load) here
    times: dict[str, list[float]] = {"separate": [], "fused": []}
    for _ in range(repeats):
        t0 = time.process_time()
        alternate(separate, steps)
        times["separate"].append((time.process_time() - t0) / steps * 1e3)
        t0 = time.process_time()
        fused_steps(steps)
        times["fused"].append((time.process_time() - t0) / steps * 1e3)
    row = dict(separate_ms=statistics.median(times["separate"]), fused_ms=statistics.median(times["fused"]),
               compile_s=compile_s, weight_diff=diff, check_steps=check_steps)
    row["ratio"] = row["fused_ms"] / row["separate_ms"]
    print(f"team of two: separate compiled steps {row['separate_ms']:.2f} ms, fused {row['fused_ms']:.2f} ms "
          f"({row['ratio']:.2f}x), compile {compile_s:.1f} s, weights {diff:.1e} from eager after {check_steps} steps",
          flush=True)
    return row


def team_loop(rounds: int, learning_steps: int) -> list[dict[str, Any]]:
    """Per round, the eager team then the compiled one: env steps/s (CPU) on the fast physics."""
    bench_env = _load("bench_env")
    rows = []
    for k in range(rounds):
        for flag in (False, True):
            t0 = time.perf_counter()
            # the first 20 learning steps untimed, for both: the compiled team compiles in its first two
            rate = bench_env.learning_rate("fast", "reference", 200, learning_steps, seed=k,
                                           overrides={"compile_update": flag}, untimed_steps=20)
            rows.append(dict(round=k, compile_update=flag, steps_per_s=rate["learn_cpu"],
                             wall_s=time.perf_counter() - t0))
            print(f"round {k} {'compiled' if flag else 'eager'}: {rate['learn_cpu']:.1f} env steps/s (CPU)", flush=True)
    return rows


def short_study(seeds: list[int], steps: int) -> list[dict[str, Any]]:
    """Per seed: the final return of an eager and a compiled AEN-TD3 team on the cooperative env."""
    from sb3_aen.envs.cooperative import parallel_env
    from sb3_aen.multiagent import evaluate_team, make_team

    hyper = _load("bench_coop_learning").HYPERPARAMS
    rows = []
    for seed in seeds:
        returns, teams = {}, {}
        # the control: eager training whose Adam only rounds differently (fused=True), to show how far any
        # change of floating-point order carries a run on this task
        variants = {"eager": {}, "compiled": {"compile_update": True},
                    "fused": {"policy_kwargs": {**hyper["policy_kwargs"], "optimizer_kwargs": {"fused": True}}}}
        for name, extra in variants.items():
            team = make_team(parallel_env(n_agents=2), "AENTD3", seed=seed, **{**hyper, **extra})
            team.learn(steps)
            returns[name] = evaluate_team(team, parallel_env(n_agents=2), n_episodes=10, seed=10_000).mean_return
            teams[name] = team
        diff = max(max_weight_diff(teams["eager"].models[a], teams["compiled"].models[a]) for a in teams["eager"].models)
        rows.append(dict(seed=seed, eager=returns["eager"], compiled=returns["compiled"], fused=returns["fused"],
                         weight_diff=diff))
        print(f"seed {seed}: return eager {returns['eager']:.2f}, compiled {returns['compiled']:.2f}, eager with fused "
              f"Adam {returns['fused']:.2f}; compiled and eager weights {diff:.1e} apart", flush=True)
    return rows


def tables(step_rows: list[dict[str, Any]], loop_rows: list[dict[str, Any]],
           study_rows: list[dict[str, Any]] | None = None, fused_row: dict[str, Any] | None = None) -> str:
    out = []
    if step_rows:
        out += ["| gradient step (CPU ms) | eager | compile_update | compiled / eager | compile (s) | "
                "max weight diff after the check steps |", "|---|---:|---:|---:|---:|---:|"]
        out += [f"| {LEARNERS.get(r['learner'], r['learner'])} | {r['eager_ms']:.2f} | {r['compiled_ms']:.2f} | "
                f"{r['ratio']:.2f}x | {r['compile_s']:.1f} | {r['weight_diff']:.1e} ({r['check_steps']} steps) |"
                for r in step_rows]
    if loop_rows:
        eager = [r["steps_per_s"] for r in loop_rows if not r["compile_update"]]
        compiled = [r["steps_per_s"] for r in loop_rows if r["compile_update"]]
        e, c = statistics.median(eager), statistics.median(compiled)
        out += ["", "| AEN-TD3 team loop, fast physics (env steps/s, CPU) | eager | compile_update | compiled / eager |",
                "|---|---:|---:|---:|",
                f"| median of {len(eager)} rounds ({', '.join(f'{a:.1f} / {b:.1f}' for a, b in zip(eager, compiled))}) "
                f"| {e:.1f} | {c:.1f} | {c / e:.2f}x |"]
    if fused_row:
        r = fused_row
        out += ["", "| team of two AEN-TD3 agents, CPU ms per team step | both compiled, one after the other | one "
                "vmapped compiled program | fused / separate | compile (s) | max weight diff vs eager |",
                "|---|---:|---:|---:|---:|---:|",
                f"| lift sizes | {r['separate_ms']:.2f} | {r['fused_ms']:.2f} | {r['ratio']:.2f}x | {r['compile_s']:.1f} | "
                f"{r['weight_diff']:.1e} ({r['check_steps']} steps) |"]
    if study_rows:
        out += ["", "| AEN-TD3 team, cooperative env, seed | final return: eager | compile_update | eager, Adam "
                "fused=True (rounding control) | max weight diff, compiled vs eager |", "|---|---:|---:|---:|---:|"]
        out += [f"| {r['seed']} | {r['eager']:.2f} | {r['compiled']:.2f} | {r['fused']:.2f} | {r['weight_diff']:.1e} |"
                for r in study_rows]
        mean = {k: statistics.mean(r[k] for r in study_rows) for k in ("eager", "compiled", "fused")}
        sd = {k: statistics.pstdev([r[k] for r in study_rows]) for k in mean}
        out.append(f"| mean +/- sd | {mean['eager']:.2f} +/- {sd['eager']:.2f} | {mean['compiled']:.2f} +/- "
                   f"{sd['compiled']:.2f} | {mean['fused']:.2f} +/- {sd['fused']:.2f} | |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--learners", nargs="*", default=list(LEARNERS), choices=list(LEARNERS),
                        help="learners of the gradient-step table (none: skip it)")
    parser.add_argument("--steps", type=int, default=200, help="gradient steps per timed block")
    parser.add_argument("--repeats", type=int, default=5, help="timed blocks per variant (median)")
    parser.add_argument("--check-steps", type=int, default=50, help="steps before the weights are compared (>= 2)")
    parser.add_argument("--rounds", type=int, default=2, help="team-loop rounds (0: skip the loop)")
    parser.add_argument("--learning-steps", type=int, default=600, help="team-loop env steps timed per round")
    parser.add_argument("--fused-team", action="store_true", help="also time one vmapped program for a team of two")
    parser.add_argument("--study-seeds", type=int, nargs="*", default=[0, 1, 2, 3, 4], help="short-study seeds (none: skip)")
    parser.add_argument("--study-steps", type=int, default=3000, help="joint steps per short-study team")
    args = parser.parse_args(argv)
    if args.check_steps < 2 or min(args.steps, args.repeats, args.learning_steps, args.study_steps) < 1 or \
            args.rounds < 0:
        parser.error("--check-steps must be >= 2, --steps, --repeats, --learning-steps and --study-steps >= 1, "
                     "--rounds >= 0")
    from sb3_aen.common.compiled_update import compiler_problem

    problem = compiler_problem()
    if problem is not None:
        parser.error(f"compile_update cannot run here: {problem}")
    th.set_num_threads(1)
    print(f"torch {th.__version__}, one thread", flush=True)
    step_rows = gradient_steps(args.learners, args.steps, args.repeats, args.check_steps)
    loop_rows = team_loop(args.rounds, args.learning_steps) if args.rounds else []
    fused_row = fused_team(args.steps, args.repeats, args.check_steps) if args.fused_team else None
    study_rows = short_study(args.study_seeds, args.study_steps) if args.study_seeds else []
    print(tables(step_rows, loop_rows, study_rows, fused_row))


if __name__ == "__main__":
    main()
