"""Learning on the cooperative lift: AEN-TD3 against independent TD3 and centralized TD3, over several seeds.

* ``AEN-TD3``: a team of AENTD3 learners (each critic sees its partners' actions as estimated by its AEN).
* ``AEN-SAC``: a team of AENSAC learners (``--methods AEN-SAC``): the AEN's estimate in SAC's twin critics;
  ``AEN-TQC`` and ``AEN-CrossQ`` likewise (sb3-contrib).
* ``ITD3``: the same team with ``independent=True`` (no AEN; critics on the agent's own action only).
* ``central TD3``: one SB3 TD3 on the centralized view (joint observation, joint action), the paper's
  upper-bound baseline that needs communication.

Every learner uses the same hyperparameters (those of ``tests/test_coordinator_learning.py``). Each seed
is evaluated every ``--eval-every`` joint steps on ``--eval-episodes`` fixed evaluation episodes; the table
gives mean +/- std over seeds of the final return and success rate, and the return at each checkpoint.

    python benchmarks/bench_coop_learning.py [--agents 2] [--steps 3000] [--seeds 0 1 2] [--eval-every 1000]

``--set KEY=VALUE ...`` changes those hyperparameters for every method of the run (values read as ``sb3-aen train
--set`` reads them), and the table names the change beside each method: one run per setting tried, e.g.

    python benchmarks/bench_coop_learning.py --methods AEN-SAC --set ent_coef=auto_0.1
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch as th
from stable_baselines3 import TD3
from stable_baselines3.common.noise import NormalActionNoise

from sb3_aen.envs.cooperative import parallel_env
from sb3_aen.multiagent import CentralizedEnv, evaluate_team, make_team
from sb3_aen.workflows.config import apply_overrides, parse_overrides

HYPERPARAMS = dict(
    learning_starts=300,
    batch_size=128,
    learning_rate=1e-3,
    tau=0.01,
    gamma=0.9,
    policy_kwargs={"net_arch": [64, 64]},
)


SAC_FAMILY = {"AEN-SAC": "AENSAC", "AEN-TQC": "AENTQC", "AEN-CrossQ": "AENCrossQ"}  # the last two: sb3-contrib


def evaluate_central(model, env, n_episodes: int, seed: int) -> tuple[float, float]:
    returns, successes = [], []
    for k in range(n_episodes):
        obs, _ = env.reset(seed=seed if k == 0 else None)
        total, done, info = 0.0, False, {}
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, info = env.step(action)
            total += r
            done = term or trunc
        returns.append(total)
        successes.append(bool(info.get("is_success", False)))
    return float(np.mean(returns)), float(np.mean(successes))


def run(method: str, seed: int, args) -> tuple[list[float], float, float]:
    checkpoints = []
    hyperparams = apply_overrides(HYPERPARAMS, args.overrides)
    if method == "central TD3":
        env = CentralizedEnv(parallel_env(n_agents=args.agents))
        noise = NormalActionNoise(np.zeros(args.agents), 0.2 * np.ones(args.agents))
        model = TD3("MlpPolicy", env, seed=seed, action_noise=noise, device="cpu", **hyperparams)
        eval_env = CentralizedEnv(parallel_env(n_agents=args.agents))
        for k in range(args.steps // args.eval_every):
            model.learn(args.eval_every, reset_num_timesteps=(k == 0))
            ret, succ = evaluate_central(model, eval_env, args.eval_episodes, seed=1000)
            checkpoints.append(ret)
        return checkpoints, ret, succ
    if method in SAC_FAMILY:
        # SAC explores through its own entropy-tuned Gaussian policy: no action noise; otherwise the same settings
        # (CrossQ has no target networks: no tau; main refuses a tau the user set for it)
        if method == "AEN-CrossQ":
            hyperparams.pop("tau", None)
        team = make_team(parallel_env(n_agents=args.agents), SAC_FAMILY[method], seed=seed, device="cpu", **hyperparams)
    else:
        team = make_team(
            parallel_env(n_agents=args.agents),
            "AENTD3",
            seed=seed,
            independent=(method == "ITD3"),
            action_noise=NormalActionNoise(np.zeros(1), 0.2 * np.ones(1)),
            device="cpu",
            **hyperparams,
        )
    eval_env = parallel_env(n_agents=args.agents)
    for k in range(args.steps // args.eval_every):
        team.learn(args.eval_every, reset_num_timesteps=(k == 0))
        result = evaluate_team(team, eval_env, args.eval_episodes, seed=1000)
        checkpoints.append(result.mean_return)
    return checkpoints, result.mean_return, float(result.success_rate or 0.0)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agents", type=int, default=2)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--eval-every", type=int, default=1000)
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--methods", nargs="+", default=["AEN-TD3", "ITD3", "central TD3"],
                        choices=["AEN-TD3", *SAC_FAMILY, "ITD3", "central TD3"])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", dest="set_",
                        help="override hyperparameters of every method, e.g. ent_coef=auto_0.1 learning_rate=3e-4")
    args = parser.parse_args(argv)
    try:
        args.overrides = parse_overrides(args.set_)
    except ValueError as exc:
        parser.error(str(exc))
    if args.agents < 2:
        parser.error("--agents: a team has at least 2 agents")
    if args.eval_every < 1 or args.steps < args.eval_every:
        parser.error(f"--steps ({args.steps}) must be at least --eval-every ({args.eval_every}), which is at least 1")
    if args.eval_episodes < 1 or args.threads < 1:
        parser.error("--eval-episodes and --threads are at least 1")
    if "tau" in args.overrides and "AEN-CrossQ" in args.methods:  # up front, not after the other methods trained
        parser.error("AEN-CrossQ has no target networks and takes no tau: run it without tau=... in --set")
    setting = ", ".join(f"{k}={v}" for k, v in args.overrides.items())
    th.set_num_threads(args.threads)

    rows = []
    for method in args.methods:
        curves, finals, succs, secs = [], [], [], []
        for seed in args.seeds:
            start = time.perf_counter()
            curve, final, succ = run(method, seed, args)
            secs.append(time.perf_counter() - start)
            curves.append(curve)
            finals.append(final)
            succs.append(succ)
            print(f"{method} seed {seed}: returns {[round(c, 1) for c in curve]}, success {succ:.2f}, {secs[-1]:.0f}s",
                  flush=True)
        curves_arr = np.array(curves)
        label = f"{method} ({setting})" if setting else method
        rows.append((label, curves_arr.mean(0), curves_arr.std(0), np.mean(finals), np.std(finals),
                     np.mean(succs), np.std(succs), np.mean(secs), finals))

    marks = [args.eval_every * (k + 1) for k in range(args.steps // args.eval_every)]
    print(f"\ncooperative lift, {args.agents} agents, {args.steps} joint steps, seeds {args.seeds}, "
          f"{args.eval_episodes} eval episodes (seed 1000); mean +/- std over seeds")
    print("| method | " + " | ".join(f"return @{m}" for m in marks) + " | final success | per-seed final | s/seed |")
    print("|---|" + "---|" * len(marks) + "---|---|---|")
    for method, mean, std, _fm, _fs, sm, ss, sec, finals in rows:
        cells = " | ".join(f"{m:.1f} +/- {s:.1f}" for m, s in zip(mean, std))
        print(f"| {method} | {cells} | {sm:.2f} +/- {ss:.2f} | {', '.join(f'{f:.1f}' for f in finals)} | {sec:.0f} |")


if __name__ == "__main__":
    main()
