"""Time per gradient step of AENTD3.train against SB3's TD3.train, side by side in one run.

Both learners see the two-arm lift agent's sizes: x of 12 (own 6 + partner 6), a^i of 3, a^o of 3, the same
hidden layers and batch. TD3 is given the same observation and own action (its critic lacks a^o); the
difference is the AEN, one actor-sized network with its own Adam step. Target: ratio <= 1.25.

    python benchmarks/bench_update.py [--steps 300] [--repeats 5]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import TD3

from sb3_aen import AENTD3, ObservationLayout


class AgentView(gym.Env):
    observation_space = spaces.Box(-np.pi, np.pi, shape=(12,), dtype=np.float32)
    action_space = spaces.Box(-0.04, 0.04, shape=(3,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        return np.zeros(12, dtype=np.float32), {}

    def step(self, action):
        return np.zeros(12, dtype=np.float32), 0.0, False, False, {}


def build(algo: str, net_arch: list[int], batch_size: int):
    common = dict(batch_size=batch_size, policy_kwargs=dict(net_arch=net_arch), seed=0, device="cpu", buffer_size=20_000)
    if algo == "td3":
        model = TD3("MlpPolicy", AgentView(), **common)
    else:
        model = AENTD3(
            "MlpPolicy",
            AgentView(),
            observation_layout=ObservationLayout(own=(0, 6), partners=[(6, 12)]),
            partner_action_space=spaces.Box(-0.04, 0.04, shape=(3,), dtype=np.float32),
            independent=(algo == "itd3"),
            **common,
        )
    # Fill the buffer with random transitions without stepping anything.
    rng = np.random.default_rng(0)
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(None, [""]))
    buf = model.replay_buffer
    n = 10_000
    buf.observations[:n] = rng.uniform(-1, 1, (n, 1, 12))
    buf.next_observations[:n] = rng.uniform(-1, 1, (n, 1, 12))
    buf.actions[:n] = rng.uniform(-1, 1, (n, 1, 3))
    buf.rewards[:n] = rng.normal(size=(n, 1))
    if hasattr(buf, "partner_actions"):
        buf.partner_actions[:n] = rng.uniform(-1, 1, (n, 1, 3))
    buf.pos = n
    return model


def time_train(model, steps: int) -> float:
    """Seconds of this process's CPU time per gradient step (CPU time, not wall time: on a shared machine
    other processes stretch the wall clock, not the work done here)."""
    model.train(gradient_steps=20, batch_size=model.batch_size)  # warm-up
    t0 = time.process_time()
    model.train(gradient_steps=steps, batch_size=model.batch_size)
    return (time.process_time() - t0) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    th.set_num_threads(args.threads)

    rows = []
    for net_arch, batch in (([128, 128], 256), ([256, 256], 256)):
        models = {name: build(name, net_arch, batch) for name in ("td3", "aen_td3", "itd3")}
        times: dict[str, list[float]] = {name: [] for name in models}
        for _ in range(args.repeats):  # interleaved, so drift of the machine hits all alike
            for name, model in models.items():
                times[name].append(time_train(model, args.steps))
        med = {k: float(np.median(v)) for k, v in times.items()}
        rows.append((net_arch, batch, med))

    print(f"threads={args.threads} steps={args.steps} repeats={args.repeats} "
          "(median CPU ms per gradient step, one torch thread)")
    print("| hidden layers | batch | TD3 ms | AEN-TD3 ms | ITD3 ms | AEN-TD3 / TD3 | ITD3 / TD3 |")
    print("|---|---|---|---|---|---|---|")
    for net_arch, batch, med in rows:
        print(
            f"| {net_arch} | {batch} | {med['td3'] * 1e3:.2f} | {med['aen_td3'] * 1e3:.2f} | {med['itd3'] * 1e3:.2f} "
            f"| {med['aen_td3'] / med['td3']:.3f} | {med['itd3'] / med['td3']:.3f} |"
        )


if __name__ == "__main__":
    main()
