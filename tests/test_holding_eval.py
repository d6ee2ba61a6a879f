"""Issue 36 item 1: the periodic evaluation over K perturbed starts (``--eval-starts``) and the best/ it chooses."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_aen.cli import main
from sb3_aen.envs.two_arm_lift import CentralizedTwoArmLift
from sb3_aen.td3 import TD3
from sb3_aen.workflows.run_callbacks import EVAL_FIELDS, PeriodicEvalCallback, evaluation_rank
from sb3_aen.workflows.config import ConfigError
from sb3_aen.workflows.holding_eval import (
    DEFAULT_EVAL_STARTS,
    MAX_EVAL_STARTS,
    eval_start_indices,
    resolve_eval_starts,
    starts_env_kwargs,
)
from sb3_aen.workflows.io import read_csv
from sb3_aen.workflows.runs import read_run
from sb3_aen.workflows.training import TrainingStopped, resume_run, train_run

th.set_num_threads(1)

# 10-step episodes, a few gradient steps, small nets (as tests/test_workflows.py)
LIFT = dict(
    env_kwargs={"horizon": 10},
    model_kwargs={"learning_starts": 10, "batch_size": 16, "buffer_size": 1000, "policy_kwargs": {"net_arch": [16]}},
)


# -- the rule ------------------------------------------------------------------------------------------------------
def test_best_is_ranked_by_starts_held_then_the_nominal_lift_then_return():
    held_more = {"starts_lifted": 4, "success": 0.0, "return": 1.0}
    held_less_but_lifts = {"starts_lifted": 3, "success": 1.0, "return": 99.0}
    same_held_lifts = {"starts_lifted": 3, "success": 1.0, "return": 50.0}
    same_held_fails = {"starts_lifted": 3, "success": 0.0, "return": 200.0}
    ranked = sorted([same_held_fails, held_less_but_lifts, held_more, same_held_lifts], key=evaluation_rank, reverse=True)
    assert ranked == [held_more, held_less_but_lifts, same_held_lifts, same_held_fails]
    # without starts (K = 0, or a row written before them) the rule is the old one: success, then return
    assert evaluation_rank({"success": 1.0, "return": 1.0}) > evaluation_rank({"success": 0.0, "return": 9.0})


@pytest.fixture(scope="module")
def td3_on_lift():
    env = Monitor(CentralizedTwoArmLift(horizon=8, shared_features=True))
    model = TD3("MlpPolicy", DummyVecEnv([lambda: env]), learning_starts=10**6, buffer_size=1000,
                policy_kwargs={"net_arch": [8]}, seed=0)
    yield model
    env.close()


def test_the_callback_saves_best_by_starts_held(tmp_path, td3_on_lift):
    """A later evaluation that holds more starts replaces a higher-return nominal lift as best/; a resumed callback
    ranks the evaluations in its JSON the same way."""
    results = iter([(9.0, 1.0, 1), (5.0, 0.0, 3), (8.0, 1.0, 3), (20.0, 1.0, 2)])  # steps 2, 4, 6, 8
    bests = []

    def evaluate(m):
        ret, success, held = next(results)
        return {"return": ret, "success": success, "starts": 3, "starts_lifted": held, "starts_success_rate": held / 3}

    cb = PeriodicEvalCallback(evaluate, eval_freq=2, json_path=tmp_path / "ev.json", csv_path=tmp_path / "ev.csv",
                              on_best=lambda m, row: bests.append(row["timesteps"]))
    td3_on_lift.learn(6, callback=cb)
    assert bests == [2, 4, 6]  # 4: 3 starts held beats a nominal lift holding 1; 6: same starts, and it lifts
    resumed = PeriodicEvalCallback(evaluate, eval_freq=2, json_path=tmp_path / "ev.json",
                                   on_best=lambda m, row: bests.append(row["timesteps"]))
    td3_on_lift.learn(2, callback=resumed, reset_num_timesteps=False)
    assert resumed.best_timesteps == 6 and bests[-1] == 6  # 20.0 at step 8 held only 2: not better
    rows = read_csv(tmp_path / "ev.csv")
    assert [r["starts_lifted"] for r in rows] == ["1", "3", "3"]
    assert {"starts", "starts_lifted", "starts_success_rate"} <= set(EVAL_FIELDS)


# -- the option ----------------------------------------------------------------------------------------------------
def test_eval_starts_defaults_and_refusals():
    assert resolve_eval_starts(None, "two_arm_lift", "mujoco") == DEFAULT_EVAL_STARTS["two_arm_lift"] > 0
    assert resolve_eval_starts(None, "two_arm_lift", "robosuite") == 0  # no perturbed starts there
    assert resolve_eval_starts(None, "cooperative", "mujoco") == 0
    assert resolve_eval_starts(0, "cooperative", "mujoco") == 0
    for bad, match in [(-1, ">= 0"), (True, ">= 0"), (2.5, ">= 0"), (MAX_EVAL_STARTS + 1, "at most")]:
        with pytest.raises(ConfigError, match=match):
            resolve_eval_starts(bad, "two_arm_lift", "mujoco")
    with pytest.raises(ConfigError, match="two_arm_lift env"):
        resolve_eval_starts(3, "cooperative", "mujoco")
    with pytest.raises(ConfigError, match="mujoco backend"):
        resolve_eval_starts(3, "two_arm_lift", "robosuite")


def test_the_evaluation_starts_come_from_a_bank_training_never_uses():
    """The evaluation's bank is drawn apart: none of its starts is a start of the training bank (which training
    episodes with init_noise and the judges use), and the env says which start an episode began from."""
    train = CentralizedTwoArmLift(horizon=4, init_noise=1.0, physics="fast")
    held_out = CentralizedTwoArmLift(horizon=4, **starts_env_kwargs({"physics": "fast"}))
    try:
        qpos = [np.array([s.qpos for s in env.parallel.start_bank.states]) for env in (train, held_out)]
        assert qpos[0].shape == qpos[1].shape
        # every eval start differs from every training start (pot pose and arm joints)
        gaps = np.abs(qpos[1][:, None, :] - qpos[0][None, :, :]).max(axis=2)
        assert gaps.min() > 1e-4
        _, info = held_out.reset(seed=eval_start_indices(3)[-1])
        assert info["start_index"] == 2
    finally:
        train.close()
        held_out.close()
    with pytest.raises(ValueError, match="start_bank"):
        CentralizedTwoArmLift(horizon=4, start_bank="judge")


# -- end to end ----------------------------------------------------------------------------------------------------
def test_a_run_evaluates_its_starts_logs_them_and_keeps_them_on_resume(tmp_path, monkeypatch):
    from tests.test_workflows import _SignalAt  # the signal helper of the resume tests
    import signal

    from sb3_aen.workflows import training

    real = training._callbacks

    def stopped_at_20(*args, **kwargs):
        cbs, evaluator = real(*args, **kwargs)
        return [*cbs, _SignalAt(20, signal.SIGTERM)], evaluator

    monkeypatch.setattr(training, "_callbacks", stopped_at_20)
    with pytest.raises(TrainingStopped):
        train_run("aen_td3", 0, 40, tmp_path / "r", eval_freq=10, eval_starts=2, **LIFT)
    monkeypatch.setattr(training, "_callbacks", real)
    assert read_run(tmp_path / "r").manifest["eval_starts"] == 2
    resume_run(tmp_path / "r")
    rows = read_csv(tmp_path / "r" / "evaluations.csv")
    assert [int(r["timesteps"]) for r in rows] == [10, 20, 30, 40]
    assert all(r["starts"] == "2" and 0 <= int(r["starts_lifted"]) <= 2 for r in rows)  # resumed with the run's K
    run = read_run(tmp_path / "r")
    data = json.loads((tmp_path / "r" / "evaluations.json").read_text())
    best = max(data["evaluations"], key=evaluation_rank)  # ties keep the earlier: max returns the first maximum
    assert data["best_timesteps"] == best["timesteps"] == run.manifest["best_evaluation"]["timesteps"]
    assert read_run(tmp_path / "r" / "best").manifest["final_evaluation"]["starts"] == 2
    tags = _tensorboard_tags(tmp_path / "r" / "tb")
    assert {"eval/starts_success_rate", "eval/starts_lifted"} <= tags


def _tensorboard_tags(folder) -> set[str]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags: set[str] = set()
    for events in folder.rglob("events.out.tfevents.*"):
        acc = EventAccumulator(str(events))
        acc.Reload()
        tags |= set(acc.Tags()["scalars"])
    return tags


def test_cli_eval_starts(tmp_path, capsys):
    assert main(["train", "--algo", "td3", "--env", "cooperative", "--eval-starts", "3", "--out", str(tmp_path / "c"),
                 "--timesteps", "10", "--no-progress-bar"]) == 2
    assert "--eval-starts needs the two_arm_lift env" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()
    assert main(["train", "--resume", str(tmp_path / "c"), "--eval-starts", "3"]) == 2
    assert "cannot change on --resume" in capsys.readouterr().err


def test_a_run_trained_on_perturbed_starts_is_evaluated_from_the_nominal_start(tmp_path):
    """The periodic evaluation is the judge's nominal one (no start noise, no randomization): before issue 36 a run
    trained with init_noise evaluated start 0 of its training bank under the name 'nominal'."""
    from sb3_aen.workflows.evaluation import evaluate_run

    perturbed = {**LIFT, "env_kwargs": {"horizon": 10, "init_noise": 1.0, "randomize": {"mass": (0.8, 1.2)}}}
    run_dir = train_run("td3", 0, 20, tmp_path / "r", eval_freq=0, eval_starts=1, **perturbed)
    logged = read_run(run_dir).manifest["final_evaluation"]
    judged = evaluate_run(run_dir, out="")  # the run's physics, nominal start, noise-free
    assert logged["final_height"] == judged["final_height"] and logged["return"] == judged["return"]


def test_evaluate_judges_the_starts_from_first_start_and_names_its_file(tmp_path, monkeypatch):
    """`evaluate --starts N --first-start F`: the fresh judge's starts (20-69) from the CLI, in a file of their own."""
    from sb3_aen.workflows import evaluation
    from sb3_aen.workflows.evaluation import evaluate_run

    run_dir = train_run("td3", 0, 20, tmp_path / "r", eval_freq=0, eval_starts=0, **LIFT)
    asked, real = [], evaluation.evaluate_policy

    def recording(*args, **kwargs):  # the real evaluation, noting which starts it was asked for
        asked.append(None if kwargs.get("seeds") is None else list(kwargs["seeds"]))
        return real(*args, **kwargs)

    monkeypatch.setattr(evaluation, "evaluate_policy", recording)
    assert main(["evaluate", str(run_dir), "--starts", "2", "--first-start", "20"]) == 0
    assert asked == [None, [20, 21]]  # the nominal start, then starts 20 and 21
    written = json.loads((run_dir / "evaluation_mujoco_starts20-21.json").read_text())
    assert written["starts"]["episodes"] == 2
    assert not (run_dir / "evaluation_mujoco_starts2.json").exists()
    for bad, match in [(dict(starts=0, first_start=20), "needs --starts"),
                       (dict(starts=10, first_start=250), "the last one judged would be 259"),
                       (dict(starts=2, first_start=-1), "--first-start must be")]:
        with pytest.raises(ConfigError, match=match):
            evaluate_run(run_dir, out="", **bad)
