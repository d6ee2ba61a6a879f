"""Fine-tune a trained run under tighter safety limits (paper section 3.3: delta 0.015, then 0.01).

``finetune_run`` continues the run's checkpoint at each delta in turn, changing the limit on the live env
with :class:`sb3_aen.callbacks.DeltaScheduleCallback`; the callback also works on your own ``model.learn``
(shown at the end). Trains a tiny run first if none is given.

    python examples/finetune_tight_delta.py [RUN] [--timesteps 200]
"""

import argparse

import gymnasium as gym
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_aen import Coordinator
from sb3_aen.callbacks import DeltaScheduleCallback, TaskMetricsCallback
from sb3_aen.envs.two_arm_lift import parallel_env
from sb3_aen.td3 import TD3
from sb3_aen.workflows import evaluate_run, finetune_run, read_run, train_run

torch.set_num_threads(1)

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("run", nargs="?", help="a run folder from `sb3-aen train` (default: train a tiny one)")
parser.add_argument("--timesteps", type=int, default=200, help="steps per delta stage (the paper: 200000)")
args = parser.parse_args()

run = args.run or train_run(
    "td3",
    0,
    300,
    "runs/example_ft_parent",
    env_kwargs={"horizon": 50},
    model_kwargs={"learning_starts": 100},
    eval_freq=0,
    overwrite=True,
)
tight = finetune_run(run, deltas=(0.015, 0.01), timesteps=args.timesteps, out_dir=f"{run}_ft", overwrite=True, eval_freq=0)
for delta in (0.02, 0.015, 0.01):
    r = evaluate_run(tight, delta=delta, out="")
    print(f"delta {delta}: final height {r['final_height']:.3f} m, safety stop {bool(r['safety_violations'])}")

# The callback on an ordinary SB3 model (or a team): tighten after 100 steps of this learn() call.
info = read_run(tight)
env_kwargs = info.env_kwargs  # the run's env: shared features, horizon, ...
metrics = TaskMetricsCallback()
callbacks = [DeltaScheduleCallback({0: 0.015, 100: 0.01}), metrics]
if info.kind == "team":  # e.g. checkpoints/aen_td3: one AENTD3 per arm, driven by the Coordinator
    team = Coordinator.load(info.model_path, env=parallel_env(**env_kwargs))
    team.learn(200, reset_num_timesteps=False, callback=callbacks)
else:
    env = DummyVecEnv([lambda: gym.make("sb3_aen/TwoArmLift-v0", **env_kwargs)])
    model = TD3.load(info.model_path, env=env)
    model.learn(200, reset_num_timesteps=False, callback=callbacks)
print("deltas seen per episode:", [e["delta"] for e in metrics.episodes])
