"""Evaluate checkpoints without noise: a run folder, a team folder, or a bare centralized TD3 zip.

    python examples/evaluate_zip.py [PATH ...]

With no argument it evaluates the shipped checkpoints under checkpoints/ if there are any, else trains a tiny
TD3 run and evaluates its zip. The same as ``sb3-aen evaluate PATH``.
"""

import sys
from pathlib import Path

import torch

from sb3_aen.workflows import evaluate_checkpoint, evaluate_run, format_table, train_run

torch.set_num_threads(1)

paths = [Path(p) for p in sys.argv[1:]]
if not paths:
    paths = [p for p in (Path("checkpoints/td3"), Path("checkpoints/aen_td3")) if p.is_dir()]
if not paths:
    run = train_run(
        "td3",
        0,
        200,
        "runs/example_eval",
        env_kwargs={"horizon": 50},
        model_kwargs={"learning_starts": 100},
        eval_freq=0,
        overwrite=True,
    )
    paths = [run / "model.zip"]

rows = []
for path in paths:
    if (path / "run.json").is_file():
        rows.append(evaluate_run(path, episodes=1))  # env rebuilt from the run's config
    else:
        # a bare zip or team folder: the env comes from the preset's env_kwargs (sb3_aen/presets/td3.yml for a zip,
        # aen_td3.yml for a team folder), at the task's own 200-step horizon: a shorter one would fail every lift
        rows.append(evaluate_checkpoint(path, episodes=1))
print(format_table(rows))
