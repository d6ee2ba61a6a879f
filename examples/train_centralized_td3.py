"""Train the paper's centralized TD3 baseline on the two-arm lift (joint view ``sb3_aen/TwoArmLift-v0``).

The hyperparameters come from the preset ``sb3_aen/presets/td3.yml`` (rl-zoo3 format); anything passed here overrides
them. The budget below is a smoke run (about a minute on 2 cores); the paper-scale run is
``timesteps=150_000`` (or ``sb3-aen train --algo td3 --seed 0``).

    python examples/train_centralized_td3.py [--timesteps 600] [--out runs/example_td3]
"""

import argparse

import torch

from sb3_aen.workflows import evaluate_run, train_run

torch.set_num_threads(1)

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--timesteps", type=int, default=600)
parser.add_argument("--out", default="runs/example_td3")
args = parser.parse_args()

run = train_run(
    "td3",
    seed=0,
    timesteps=args.timesteps,
    out_dir=args.out,
    backend="mujoco",  # "robosuite" for the reference backend (several times slower)
    env_kwargs={"horizon": 50},  # shorter episodes for the smoke run (the task's horizon is 200)
    model_kwargs={"learning_starts": 200},
    eval_freq=300,
    overwrite=True,
)
result = evaluate_run(run)
print(f"{run}: final pot height {result['final_height']:.3f} m, success {result['successes']}/{result['episodes']}")
print(f"TensorBoard: tensorboard --logdir {run}/tb")
