"""Where one env step of an AEN-TD3 team goes: each piece timed alone, against the whole loop.

An AEN-TD3 team (the committed ``sb3_aen/presets/aen_td3.yml``, fast physics, ``torch.set_num_threads(1)``) first
learns ``--warmup`` steps (its warm-up and some gradient steps, so the buffer and the networks are real). Then
each piece of a team env step runs ``--repeats`` times on its own, on CPU time: the env step; per agent its
``predict`` (collection), the AEN estimate stored with the transition, the replay sample, the TD target, the
critics' forward/backward and Adam step, the actor's and AEN's forward/backward and Adam steps and the soft
update of the targets (these three every ``policy_delay``-th step, so weighted 1/d), and the two training-mode
switches (``train`` and ``predict`` each make one). Last, ``--loop`` steps of the real loop
(``team.learn``) are timed; what the pieces do not account for is the Coordinator's and SB3's bookkeeping
(callbacks, info buffers, the transition's ``add``, logger).

Cheap to run (no profiler hooks, which inflate small calls), and it runs against any checkout::

    taskset -c 0 python benchmarks/profile_team_step.py                 # this checkout
    PYTHONPATH=../old_tree taskset -c 0 python benchmarks/profile_team_step.py   # another one
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "osmesa")
sys.path.insert(0, str(Path(__file__).resolve().parent))


def _cpu_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()
    t0 = time.process_time()
    for _ in range(repeats):
        fn()
    return (time.process_time() - t0) / repeats * 1e3


def _agent_pieces(model, x: np.ndarray) -> list[tuple[str, Callable[[], object], float]]:  # type: ignore[no-untyped-def]
    """One agent's pieces of a team env step: (name, call, weight per env step)."""
    from torch.nn import functional as F

    batch = model.replay_buffer.sample(model.batch_size)
    target = model.td_target(batch)
    delay = 1.0 / model.policy_delay

    def critic_backward() -> None:
        current = model.critic(batch.observations, model.policy.critic_input(batch.actions, batch.partner_actions))
        loss = sum(F.mse_loss(q, target) for q in current)
        model.critic.optimizer.zero_grad()
        loss.backward()  # type: ignore[union-attr]

    def actor_backward() -> None:
        actor_loss, aen_loss = model._actor_and_aen_losses(batch, batch.partner_actions)
        model.actor.optimizer.zero_grad()
        model.aen.optimizer.zero_grad()
        (actor_loss + aen_loss).backward()

    def actor_steps() -> None:
        model.actor.optimizer.step()
        model.aen.optimizer.step()

    def soft_update() -> None:
        if hasattr(model, "_soft_update_targets"):
            model._soft_update_targets()
        else:  # checkouts before issue 26
            from stable_baselines3.common.utils import polyak_update

            polyak_update(model.critic.parameters(), model.critic_target.parameters(), model.tau)
            polyak_update(model.actor.parameters(), model.actor_target.parameters(), model.tau)
            model._update_aen_target()

    def mode_switches() -> None:
        model.policy.set_training_mode(True)
        model.policy.set_training_mode(False)

    critic_backward()  # the optimizers' steps below need gradients
    actor_backward()
    return [
        ("predict (collection)", lambda: model.predict(x), 1.0),
        ("AEN estimate stored with the transition", lambda: model._estimate_scaled(x[None]), 1.0),
        ("replay sample", lambda: model.replay_buffer.sample(model.batch_size), 1.0),
        ("TD target (target actor, AEN, critics)", lambda: model.td_target(batch), 1.0),
        ("critics forward + backward", critic_backward, 1.0),
        ("critics Adam step", model.critic.optimizer.step, 1.0),
        ("actor + AEN forward + backward (1/d)", actor_backward, delay),
        ("actor + AEN Adam steps (1/d)", actor_steps, delay),
        ("soft update of the targets (1/d)", soft_update, delay),
        ("training-mode switches (train + predict)", mode_switches, 1.0),
    ]


def profile(warmup: int, repeats: int, loop: int, seed: int = 0) -> tuple[list[tuple[str, float]], float]:
    import torch as th

    from sb3_aen.workflows.training import build_model, resolve_run_config

    th.set_num_threads(1)
    cfg = resolve_run_config("aen_td3", "two_arm_lift", overrides={"learning_starts": min(200, warmup // 2)},
                             env_kwargs={"physics": "fast", "init_noise": 1.0})
    team, penv = build_model(cfg, "two_arm_lift", "mujoco", seed)
    team.learn(warmup)

    obs, _ = penv.reset(seed=seed)
    rng = np.random.default_rng(seed)

    def env_step() -> None:
        nonlocal obs
        actions = {a: penv.action_space(a).sample() * 0.1 for a in penv.agents}
        obs, _, terms, truncs, _ = penv.step(actions)
        if any(terms.values()) or any(truncs.values()):
            obs, _ = penv.reset(seed=int(rng.integers(1 << 30)))

    rows: list[tuple[str, float]] = [("env step (fast physics)", _cpu_ms(env_step, repeats))]
    parts: dict[str, float] = {}
    for agent, model in team.models.items():
        x = team.specs[agent].observation(obs, team._shared_now() if team._uses_shared else None)
        for name, fn, weight in _agent_pieces(model, x):
            parts[name] = parts.get(name, 0.0) + weight * _cpu_ms(fn, repeats)
    rows += [(f"{name}, both agents", ms) for name, ms in parts.items()]

    t0 = time.process_time()
    team.learn(loop, reset_num_timesteps=False)
    loop_ms = (time.process_time() - t0) / loop * 1e3
    penv.close()
    return rows, loop_ms


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--warmup", type=int, default=600, help="team steps learned before timing")
    parser.add_argument("--repeats", type=int, default=300, help="calls per piece")
    parser.add_argument("--loop", type=int, default=600, help="team loop steps timed at the end")
    args = parser.parse_args(argv)
    if min(args.warmup, args.repeats, args.loop) < 1:
        parser.error("--warmup, --repeats and --loop must be >= 1")
    import sb3_aen

    rows, loop_ms = profile(args.warmup, args.repeats, args.loop)
    accounted = sum(ms for _, ms in rows)
    print(f"sb3_aen from {Path(sb3_aen.__file__).parent}; CPU ms per team env step (2 agents, one gradient step each)")
    print("| piece | ms | share of the loop step |")
    print("|---|---:|---:|")
    for name, ms in rows:
        print(f"| {name} | {ms:.2f} | {ms / loop_ms:.0%} |")
    print(f"| bookkeeping (loop step minus the pieces) | {loop_ms - accounted:.2f} | {(loop_ms - accounted) / loop_ms:.0%} |")
    print(f"| **loop step (team.learn)** | **{loop_ms:.2f}** | {1000 / loop_ms:.1f} env steps/s |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
