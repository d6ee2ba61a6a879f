"""Coordinator overhead: a team's training throughput against the sum of its parts, side by side in one run.

Per joint step the team (``Coordinator.learn``) has every model pick an action, steps the env once, has
every model store its transition and train. Two ways of splitting the team's wall time, both in one run:

* **in-run attribution** (the headline number): during the timed ``team.learn`` the env's ``step`` and each
  model's ``train``, ``_sample_action`` and ``_store_transition`` are wrapped with timers (about a
  microsecond per call). ``overhead = team - (env + train + act+store)`` is what the coordinator itself adds
  (views, callbacks, bookkeeping). Measured inside the same run, the parts see the same machine load as
  the total, so the ratio holds on a busy machine too.
* **standalone parts**: the env stepped alone with random actions, each model's ``train`` called alone as
  often as in the team run, each model's act+store alone; best of ``--rounds``, interleaved with the team
  runs. Sensitive to load from other processes; reported for completeness.

As a reference the same split is measured for SB3's own single-model loop: ``TD3.learn`` on the
centralized view of the env. Target: coordinator overhead <= 5 % of the team's time.

    python benchmarks/bench_coordinator.py [--algo AENTD3] [--agents 2] [--steps 2000] [--rounds 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch as th
from stable_baselines3 import TD3
from stable_baselines3.common.logger import configure

from sb3_aen.envs.cooperative import parallel_env
from sb3_aen.multiagent import CentralizedEnv, make_team


class Timers:
    """Wrap bound methods with accumulating perf_counter timers (instance attributes shadow the class's)."""

    def __init__(self) -> None:
        self.total: dict[str, float] = {}
        self._wrapped: list[tuple[object, str]] = []

    def wrap(self, obj: object, name: str, bucket: str) -> None:
        inner = getattr(obj, name)
        self.total.setdefault(bucket, 0.0)
        clock, total = time.perf_counter, self.total

        def timed(*args, **kwargs):
            start = clock()
            try:
                return inner(*args, **kwargs)
            finally:
                total[bucket] += clock() - start

        setattr(obj, name, timed)
        self._wrapped.append((obj, name))

    def unwrap(self) -> None:
        for obj, name in self._wrapped:
            delattr(obj, name)
        self._wrapped.clear()

    def reset(self) -> None:
        for k in self.total:
            self.total[k] = 0.0


def time_env_alone(env, steps: int, seed: int = 0) -> float:
    rng = np.random.default_rng(seed)
    actions = [{a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32) for a in env.possible_agents}
               for _ in range(steps)]
    env.reset(seed=seed)
    start = time.perf_counter()
    for joint in actions:
        _, _, terms, truncs, _ = env.step(joint)
        if any(terms.values()) or any(truncs.values()):
            env.reset()
    return time.perf_counter() - start


def time_train_alone(model, calls: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        model.train(gradient_steps=model.gradient_steps, batch_size=model.batch_size)
    return time.perf_counter() - start


def time_act_store_alone(model, steps: int) -> float:
    """SB3's per-step model work, alone: choose an action on the current observation, store a transition."""
    last_obs = model._last_obs.copy()
    space = model.observation_space
    rng = np.random.default_rng(0)
    fake_next = [rng.uniform(space.low, space.high).astype(np.float32)[None] for _ in range(steps)]
    reward, dones, infos = np.zeros(1, dtype=np.float32), np.zeros(1, dtype=bool), [{}]
    start = time.perf_counter()
    for new_obs in fake_next:
        _, buffer_action = model._sample_action(model.learning_starts, model.action_noise, 1)
        model._store_transition(model.replay_buffer, buffer_action, new_obs, reward, dones, infos)
    elapsed = time.perf_counter() - start
    model._last_obs = last_obs  # the loop continues from its real observation
    return elapsed


def measure(loop, env, models, args) -> tuple[dict[str, float], dict[str, float]]:
    """Run ``loop(steps)`` ``--rounds`` times; return (in-run attribution, standalone parts), best of rounds."""
    in_run = {"total": np.inf}
    alone = {"total": np.inf, "env": np.inf, "train": np.inf, "act+store": np.inf}
    timers = Timers()
    for _ in range(args.rounds):
        timers.wrap(env, "step", "env")
        for m in models:
            timers.wrap(m, "train", "train")
            timers.wrap(m, "_sample_action", "act+store")
            timers.wrap(m, "_store_transition", "act+store")
        timers.reset()
        calls = [m._n_updates for m in models]
        start = time.perf_counter()
        loop(args.steps)
        total = time.perf_counter() - start
        timers.unwrap()
        if total < in_run["total"]:
            in_run = {"total": total, **timers.total}
        alone["total"] = min(alone["total"], total)
        calls = [(m._n_updates - c) // max(m.gradient_steps, 1) for m, c in zip(models, calls)]
        alone["env"] = min(alone["env"], time_env_alone(parallel_env(n_agents=args.agents), args.steps))
        alone["train"] = min(alone["train"], sum(time_train_alone(m, c) for m, c in zip(models, calls)))
        alone["act+store"] = min(alone["act+store"], sum(time_act_store_alone(m, args.steps) for m in models))
    return in_run, alone


def bench_team(args):
    env = parallel_env(n_agents=args.agents)
    team = make_team(
        env, args.algo, seed=0, learning_starts=args.learning_starts, batch_size=args.batch,
        buffer_size=args.steps * (args.rounds + 2) + args.learning_starts, policy_kwargs={"net_arch": args.net},
        device="cpu",
    )
    for model in team.models.values():
        model.set_logger(configure(None, [""]))  # no stdout/csv cost in either measurement
    team.learn(args.learning_starts + 200)  # fill buffers, get past learning_starts
    return measure(lambda n: team.learn(n, reset_num_timesteps=False), env, list(team.models.values()), args)


def bench_sb3_reference(args):
    """SB3's own loop, one TD3 on the centralized view of the same env."""
    env = CentralizedEnv(parallel_env(n_agents=args.agents))
    model = TD3("MlpPolicy", env, seed=0, learning_starts=args.learning_starts, batch_size=args.batch,
                buffer_size=args.steps * (args.rounds + 2) + args.learning_starts,
                policy_kwargs={"net_arch": args.net}, device="cpu")
    model.set_logger(configure(None, [""]))
    model.learn(args.learning_starts + 200)
    return measure(lambda n: model.learn(n, reset_num_timesteps=False), env, [model], args)


def row(name: str, t: dict[str, float], steps: int) -> str:
    parts = t["env"] + t["train"] + t["act+store"]
    overhead = t["total"] - parts
    ms = 1e3 / steps
    return (
        f"| {name} | {steps / t['total']:.0f} | {ms * t['total']:.3f} | {ms * t['env']:.3f} | {ms * t['train']:.3f} | "
        f"{ms * t['act+store']:.3f} | {ms * overhead:+.3f} | {100 * overhead / t['total']:+.1f} % |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", default="AENTD3", help="team algorithm (AENTD3, ITD3, TD3, SAC, ...)")
    parser.add_argument("--agents", type=int, default=2)
    parser.add_argument("--steps", type=int, default=2000, help="timed joint steps per round")
    parser.add_argument("--rounds", type=int, default=3, help="best of this many rounds")
    parser.add_argument("--learning-starts", type=int, default=300)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--net", type=int, nargs="+", default=[128, 128], help="hidden layers (paper: 128 units)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    th.set_num_threads(args.threads)

    team_in, team_alone = bench_team(args)
    ref_in, ref_alone = bench_sb3_reference(args)
    print(f"algo={args.algo} agents={args.agents} steps={args.steps} rounds={args.rounds} net={args.net} "
          f"batch={args.batch} torch_threads={args.threads}; ms per joint step, best of {args.rounds} rounds")
    print("| loop, split | steps/s | total ms | env ms | train ms | act+store ms | overhead ms | overhead |")
    print("|---|---|---|---|---|---|---|---|")
    print(row(f"Coordinator, {args.agents} x {args.algo}, in-run", team_in, args.steps))
    print(row(f"Coordinator, {args.agents} x {args.algo}, standalone parts", team_alone, args.steps))
    print(row("SB3 TD3.learn (centralized view), in-run", ref_in, args.steps))
    print(row("SB3 TD3.learn (centralized view), standalone parts", ref_alone, args.steps))


if __name__ == "__main__":
    main()
