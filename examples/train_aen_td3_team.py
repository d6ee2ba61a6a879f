"""Train a decentralized AEN-TD3 team (one learner per arm, no action exchange) on the two-arm lift.

Two ways: the workflow function (writes a run folder: team/, episodes.csv, evaluations, TensorBoard), and
the plain API underneath it (``make_team`` + ``Coordinator.learn``), for those who want their own loop.

    python examples/train_aen_td3_team.py [--timesteps 600] [--out runs/example_aen_td3]
"""

import argparse

import numpy as np
import torch
from stable_baselines3.common.noise import NormalActionNoise

from sb3_aen.callbacks import TaskMetricsCallback
from sb3_aen.envs.two_arm_lift import parallel_env
from sb3_aen.multiagent import evaluate_team, make_team
from sb3_aen.workflows import train_run

torch.set_num_threads(1)

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--timesteps", type=int, default=600)
parser.add_argument("--out", default="runs/example_aen_td3")
args = parser.parse_args()

# 1. The workflow: hyperparameters from the preset sb3_aen/presets/aen_td3.yml, overridden where given.
run = train_run(
    "aen_td3",
    seed=0,
    timesteps=args.timesteps,
    out_dir=args.out,
    env_kwargs={"horizon": 50},
    model_kwargs={"learning_starts": 200},
    eval_freq=300,
    overwrite=True,
)
print(f"run folder: {run} (team checkpoint in {run}/team)")

# 2. The same thing by hand: each arm is an ordinary SB3 model on its own view of the PettingZoo env.
env = parallel_env(shared_features=True, horizon=50)
team = make_team(
    env,
    "AENTD3",
    seed=0,
    learning_starts=200,
    warmup_action_std=0.1,
    actor_init_scale=0.01,
    action_noise=NormalActionNoise(np.zeros(3), 0.1 * np.ones(3)),
    policy_kwargs={"net_arch": [128, 128]},
)
metrics = TaskMetricsCallback()  # pot height, tilt, |d_t - d_0|, safety violations into each agent's logger
team.learn(args.timesteps, callback=metrics)
result = evaluate_team(team, parallel_env(shared_features=True, horizon=50), n_episodes=1)
last = metrics.episodes[-1] if metrics.episodes else {}
print(
    f"by hand: {len(metrics.episodes)} episodes, last max height {last.get('max_height')}, "
    f"eval return {result.mean_return:.1f}"
)
