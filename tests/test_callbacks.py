"""sb3_aen.callbacks on the real two-arm lift: the delta schedule really changes termination, for one SB3 model
(DummyVecEnv and SubprocVecEnv) and for a Coordinator team; task metrics reach the logger and the CSV."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from sb3_aen.callbacks import (
    EPISODE_FIELDS,
    DeltaScheduleCallback,
    PeriodicEvalCallback,
    TaskMetricsCallback,
    get_env_delta,
    set_env_delta,
)
from sb3_aen.envs.two_arm_lift import CentralizedTwoArmLift, parallel_env
from sb3_aen.multiagent import make_team
from sb3_aen.td3 import TD3

th.set_num_threads(1)

HORIZON = 8
TIGHT = 1e-6  # below the drift of any moving arm: every episode that starts after the change trips it
# No gradient steps (learning_starts beyond the budget) and small Gaussian warm-up actions: episodes at
# delta 0.02 run to the horizon, so any early end is the schedule's doing.
NO_LEARNING = dict(
    learning_starts=10**6, warmup_action_std=0.2, buffer_size=1000, policy_kwargs={"net_arch": [8]}, device="cpu"
)


def _lift_env():
    return Monitor(CentralizedTwoArmLift(horizon=HORIZON, shared_features=True))


@pytest.fixture(scope="module")
def lift_env():
    # Building the scene takes seconds once per process; later builds reuse it.
    env = _lift_env()
    yield env
    env.close()


def _episodes_split(rows, change_step):
    before = [r for r in rows if int(r["timesteps"]) <= change_step]
    after = [r for r in rows if int(r["timesteps"]) - int(r["length"]) >= change_step]
    return before, after


def test_delta_schedule_changes_termination_single_model(lift_env, tmp_path):
    venv = DummyVecEnv([lambda: lift_env])
    model = TD3("MlpPolicy", venv, seed=0, **NO_LEARNING)
    metrics = TaskMetricsCallback(tmp_path / "episodes.csv")
    schedule = DeltaScheduleCallback({0: 0.02, 2 * HORIZON: TIGHT})
    model.learn(6 * HORIZON, callback=[schedule, metrics])

    assert venv.get_attr("delta") == [TIGHT]
    assert schedule.history == [(0, 0.02), (2 * HORIZON, TIGHT)]
    before, after = _episodes_split(metrics.episodes, 2 * HORIZON)
    assert len(before) == 2 and all(r["length"] == HORIZON and not r["safety_stop"] for r in before)
    assert after and all(r["safety_stop"] and r["length"] < HORIZON and r["delta"] == TIGHT for r in after)
    with open(tmp_path / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == list(EPISODE_FIELDS)
    assert len(rows) == len(metrics.episodes)
    assert {float(r["delta"]) for r in rows} == {0.02, TIGHT}


def test_delta_schedule_through_subproc_vec_env():
    # fork: the workers inherit the compiled scene instead of building it again
    venv = SubprocVecEnv([_lift_env, _lift_env], start_method="fork")
    try:
        model = TD3("MlpPolicy", venv, seed=0, **NO_LEARNING)
        metrics = TaskMetricsCallback()
        model.learn(5 * HORIZON * 2, callback=[DeltaScheduleCallback({HORIZON * 2: TIGHT}), metrics])
        assert venv.get_attr("delta") == [TIGHT, TIGHT]
        before, after = _episodes_split(metrics.episodes, HORIZON * 2)
        assert before and all(not r["safety_stop"] for r in before)
        assert after and all(r["safety_stop"] for r in after)
    finally:
        venv.close()


def test_delta_schedule_on_a_team_and_task_metrics_in_every_agent_logger(tmp_path):
    env = parallel_env(horizon=HORIZON, shared_features=True)
    eval_env = parallel_env(horizon=HORIZON, shared_features=True)
    team = make_team(env, "AENTD3", seed=0, **NO_LEARNING)
    for agent, model in team.models.items():
        model.set_logger(configure(str(tmp_path / agent), ["csv"]))
    metrics = TaskMetricsCallback()
    team.learn(
        5 * HORIZON,
        callback=[DeltaScheduleCallback({HORIZON: 0.015, 2 * HORIZON: TIGHT}, envs=[eval_env]), metrics],
        log_interval=1,
    )
    assert env.delta == TIGHT and eval_env.delta == TIGHT
    before, after = _episodes_split(metrics.episodes, 2 * HORIZON)
    assert before[0]["delta"] == 0.015 and not before[0]["safety_stop"]
    assert after and all(r["safety_stop"] for r in after)
    for agent in team.models:
        with open(tmp_path / agent / "progress.csv") as f:
            rows = list(csv.DictReader(f))
        keys = set(rows[-1])
        assert {
            "task/pot_height_max",
            "task/pot_height_final",
            "task/tilt_max",
            "task/gripper_dist_dev_max",
            "task/success_rate",
            "task/safety_violation_rate",
            "task/delta",
        } <= keys
        assert float(rows[-1]["task/delta"]) == TIGHT
        assert float(rows[-1]["task/safety_violation_rate"]) > 0


def test_set_and_get_delta_reach_the_env_through_wrappers(lift_env):
    set_env_delta(lift_env, 0.011)
    assert get_env_delta(lift_env) == [0.011]
    assert lift_env.unwrapped.delta == 0.011
    set_env_delta(lift_env, 0.02)
    with pytest.raises(ValueError, match="set_delta"):
        set_env_delta(Monitor(__import__("gymnasium").make("Pendulum-v1")), 0.01)


@pytest.mark.parametrize("bad", [0, -0.01, float("nan"), float("inf"), "x"])
def test_delta_schedule_refuses_non_positive_delta(bad, lift_env):
    with pytest.raises(ValueError, match="delta must be"):
        DeltaScheduleCallback({0: bad})
    with pytest.raises(ValueError, match="delta must be"):
        set_env_delta(lift_env, bad)


def test_delta_schedule_refuses_bad_schedules():
    with pytest.raises(ValueError, match="empty"):
        DeltaScheduleCallback({})
    with pytest.raises(ValueError, match="timesteps"):
        DeltaScheduleCallback({-5: 0.01})


class _Counting(BaseCallback):
    def _on_step(self) -> bool:
        return True


def test_periodic_eval_callback_logs_and_writes(tmp_path, lift_env):
    venv = DummyVecEnv([lambda: lift_env])
    model = TD3("MlpPolicy", venv, seed=0, **NO_LEARNING)
    calls = []

    def evaluate(m):
        calls.append(m.num_timesteps)
        return {"return": 1.0, "success": float(m.num_timesteps >= 8), "final_height": 0.9}

    cb = PeriodicEvalCallback(evaluate, eval_freq=4, csv_path=tmp_path / "ev.csv", json_path=tmp_path / "ev.json")
    model.learn(10, callback=[cb, _Counting()])
    assert [e["timesteps"] for e in cb.evaluations] == [4, 8, 10]  # every 4 steps and at the end
    assert calls == [5, 9, 10]  # each run at the next callback, after the updates that follow its step
    assert cb.first_success_timesteps == 8
    import json

    data = json.loads((tmp_path / "ev.json").read_text())
    assert data["first_success_timesteps"] == 8 and len(data["evaluations"]) == 3
    with open(tmp_path / "ev.csv") as f:
        assert np.isclose(float(next(iter(csv.DictReader(f)))["final_height"]), 0.9)


def test_periodic_evaluations_see_the_weights_a_checkpoint_would_hold(lift_env):
    """The evaluation due at step T runs after the gradient step that follows env step T, so the last one sees
    the final weights (the saved model), not the weights one update before them."""
    model = TD3("MlpPolicy", DummyVecEnv([lambda: lift_env]), learning_starts=5, batch_size=8, seed=0)

    def weights_sum(m):  # the critic's weights: they change at every update (the actor's every policy_delay-th)
        return float(sum(p.detach().sum() for p in m.critic.parameters()))

    seen = []
    cb = PeriodicEvalCallback(lambda m: {"return": weights_sum(m)}, eval_freq=10)
    model.learn(20, callback=[cb, _Counting()])
    assert [e["timesteps"] for e in cb.evaluations] == [10, 20]
    assert cb.evaluations[-1]["return"] == weights_sum(model)
    seen.append(cb.evaluations[0]["return"])
    assert seen[0] != weights_sum(model)  # it was learning in between: the check above can fail


def test_periodic_eval_callback_reports_each_new_best(tmp_path, lift_env):
    """A success beats a higher-return failure; a later, lower return does not replace the best; a resumed
    callback keeps the best of the evaluations already in its JSON."""
    venv = DummyVecEnv([lambda: lift_env])
    model = TD3("MlpPolicy", venv, seed=0, **NO_LEARNING)
    results = iter([(5.0, 0.0), (3.0, 1.0), (9.0, 0.0), (4.0, 1.0), (3.5, 1.0)])  # at steps 2, 4, 6, 8, 10
    bests = []

    def on_best(m, row):
        bests.append(row["timesteps"])

    def evaluate(m):
        ret, success = next(results)
        return {"return": ret, "success": success}

    cb = PeriodicEvalCallback(evaluate, eval_freq=2, json_path=tmp_path / "ev.json", on_best=on_best)
    model.learn(6, callback=cb)
    assert bests == [2, 4] and cb.best_timesteps == 4  # 9.0 at step 6 failed: not better than 3.0 with success
    resumed = PeriodicEvalCallback(evaluate, eval_freq=2, json_path=tmp_path / "ev.json", on_best=on_best)
    model.learn(4, callback=resumed, reset_num_timesteps=False)
    assert resumed.best_timesteps == 8 and bests[-1] == 8  # 4.0 > 3.0, both successes; 3.5 at 10 is not
    import json

    assert json.loads((tmp_path / "ev.json").read_text())["best_timesteps"] == 8


def test_delta_schedule_scales_the_exploration_noise_with_the_limit(lift_env):
    """scale_noise: sigma follows delta / delta at the start of learn, stage after stage, for one model and a team."""
    from stable_baselines3.common.noise import NormalActionNoise

    venv = DummyVecEnv([lambda: lift_env])
    lift_env.unwrapped.set_delta(0.02)
    n = venv.action_space.shape[0]
    model = TD3("MlpPolicy", venv, seed=0, action_noise=NormalActionNoise(np.zeros(n), 0.1 * np.ones(n)), **NO_LEARNING)
    model.learn(HORIZON, callback=DeltaScheduleCallback({0: 0.015}, scale_noise=True))
    np.testing.assert_allclose(model.action_noise._sigma, 0.075)
    model.learn(HORIZON, reset_num_timesteps=False, callback=DeltaScheduleCallback({0: 0.01}, scale_noise=True))
    np.testing.assert_allclose(model.action_noise._sigma, 0.05)
    model.learn(HORIZON, reset_num_timesteps=False, callback=DeltaScheduleCallback({0: 0.02}))  # default: untouched
    np.testing.assert_allclose(model.action_noise._sigma, 0.05)

    noise = NormalActionNoise(np.zeros(6), 0.1 * np.ones(6))
    team = make_team(parallel_env(horizon=HORIZON), "AENTD3", seed=0, action_noise=noise, **NO_LEARNING)
    team.learn(HORIZON, callback=DeltaScheduleCallback({0: 0.01}, scale_noise=True))
    for m in team.models.values():
        np.testing.assert_allclose(m.action_noise._sigma, 0.05)
