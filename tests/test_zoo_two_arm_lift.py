"""rl-zoo3 on the paper's task: short ``aen_td3`` and ``aen_sac`` runs on ``sb3_aen/TwoArmLift-v0`` (MuJoCo backend)
with the lead's hyperparameter files, evaluated from the zip each wrote. About 40 s each on a loaded 2-core machine: slow."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

pytest.importorskip("rl_zoo3")

from stable_baselines3.common.evaluation import evaluate_policy

from sb3_aen.zoo import AENTeam
from sb3_aen.zoo.cli import main as zoo_main

th.set_num_threads(1)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["aen_td3", "aen_sac"])
def test_zoo_trains_and_evaluates_a_team_on_two_arm_lift(tmp_path: Path, algo: str):
    logs = tmp_path / "logs"
    # the file's warmup_policy (a controller sb3-aen's workflows build) is dropped with a warning, not an error
    with pytest.warns(UserWarning, match="warmup_policy: scripted"):
        # fmt: off
        zoo_main([
            "train", "--algo", algo, "--env", "sb3_aen/TwoArmLift-v0", "-f", str(logs), "-n", "200",
            "-params", "learning_starts:100", "buffer_size:5000", "--eval-freq", "200", "--eval-episodes", "1",
            "--seed", "0", "--num-threads", "1",
        ])
        # fmt: on
    run = logs / algo / "sb3_aen-TwoArmLift-v0_1"
    assert (run / "best_model.zip").is_file() and (run / "sb3_aen-TwoArmLift-v0_team" / "left.zip").is_file()
    team = AENTeam.load(run / "sb3_aen-TwoArmLift-v0.zip")
    assert list(team.models) == ["left", "right"]
    assert team.observation_space.shape == (15,)  # the YAML's shared_features (height, tilt, gap), also at evaluation
    env = gym.make("sb3_aen/TwoArmLift-v0", shared_features="height,tilt,gap")
    mean, _ = evaluate_policy(team, env, n_eval_episodes=1, deterministic=True, warn=False)
    assert np.isfinite(mean)
