"""Shared features of the two-arm lift: the paper's (height, tilt) and the safety-margin feature ``gap``."""

import numpy as np
import pytest

from sb3_aen.envs.two_arm_lift import CentralizedTwoArmLift, parallel_env
from sb3_aen.envs.two_arm_lift.task import resolve_shared_features


def test_resolve_shared_features():
    assert resolve_shared_features(True) == ("height", "tilt")
    assert resolve_shared_features(False) == ()
    assert resolve_shared_features("height,tilt,gap") == ("height", "tilt", "gap")
    with pytest.raises(ValueError, match="unknown feature"):
        resolve_shared_features(["height", "speed"])
    with pytest.raises(ValueError, match="twice"):
        resolve_shared_features("gap,gap")


def test_gap_tracks_the_safety_margin_and_ends_the_episode_past_one():
    env = parallel_env(shared_features="height,tilt,gap", horizon=50)
    assert env.shared_observation_space.shape == (3,)
    env.reset()
    np.testing.assert_allclose(env.shared_observation()[2], 0.0, atol=1e-6)
    # Pull the arms apart: shoulder_lift of both arms in opposite directions moves the grippers.
    gaps, info = [], None
    for _ in range(50):
        _, _, term, trunc, infos = env.step({"left": np.array([0.04, 0, 0]), "right": np.array([0.04, 0, 0])})
        info = infos["left"]
        gap = float(env.shared_observation()[2])
        gaps.append(gap)
        np.testing.assert_allclose(abs(gap), info["gripper_dist_dev"] / env.delta, rtol=1e-4, atol=1e-5)
        if term["left"] or trunc["left"]:
            break
    assert info["safety_stop"] and abs(gaps[-1]) > 1.0 and all(abs(g) <= 1.0 for g in gaps[:-1])
    # The feature is relative to the live delta (fine-tuning tightens it).
    env.reset()
    env.delta = 0.01
    env.step({"left": np.array([0.04, 0, 0]), "right": np.array([0.04, 0, 0])})
    assert abs(env.shared_observation()[2]) == pytest.approx(env.unwrapped._measure()[2] / 0.01, rel=1e-4)


def test_centralized_view_appends_all_shared_features():
    env = CentralizedTwoArmLift(shared_features=["height", "tilt", "gap"])
    obs, _ = env.reset()
    assert obs.shape == (15,) and env.observation_space.shape == (15,)
