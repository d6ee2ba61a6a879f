"""The AEN-error diagnostic (sb3_aen.multiagent.diagnostics): a per-agent callback the Coordinator installs."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure

from sb3_aen.envs.cooperative import parallel_env
from sb3_aen.multiagent import make_team, make_view_specs
from sb3_aen.multiagent.diagnostics import AENErrorCallback, has_aen

th.set_num_threads(1)

TINY = {"learning_starts": 50, "batch_size": 32, "buffer_size": 5_000, "policy_kwargs": {"net_arch": [16]}}


def _team(algo: str, n_agents: int = 2):
    return make_team(parallel_env(n_agents=n_agents), algo, seed=0, **{**TINY, "policy_kwargs": {"net_arch": [16]}})


class LocalsRecorder(BaseCallback):
    def __init__(self) -> None:
        super().__init__()
        self.joint_actions: list = []

    def _on_step(self) -> bool:
        self.joint_actions.append({a: np.array(v) for a, v in self.locals["joint_actions"].items()})
        return True


def test_team_logs_the_key_for_models_with_an_aen_only(tmp_path):
    for algo, logged in [("AENTD3", True), ("ITD3", False), ("TD3", False)]:
        team = _team(algo)
        model = team.models["agent_0"]
        assert has_aen(model) is logged
        model.set_logger(configure(str(tmp_path / algo), ["csv"]))
        team.learn(150, log_interval=1)
        log = pd.read_csv(tmp_path / algo / "progress.csv")
        assert ("aen/mse_vs_true" in log.columns) is logged, algo
        if logged:
            assert log["aen/mse_vs_true"].notna().sum() >= 2 and np.all(log["aen/mse_vs_true"].dropna() >= 0)


def test_agent_callbacks_still_run_and_see_the_joint_actions():
    team = _team("AENTD3", n_agents=3)
    recorder = LocalsRecorder()
    team.learn(20, agent_callbacks={"agent_1": recorder})
    assert recorder.n_calls == 20 and recorder.model is team.models["agent_1"]
    assert set(recorder.joint_actions[0]) == {"agent_0", "agent_1", "agent_2"}
    # what agent_1 executed is what its replay buffer stored
    np.testing.assert_allclose(
        recorder.joint_actions[-1]["agent_1"], team.models["agent_1"].replay_buffer.actions[19, 0], atol=1e-6
    )


def test_the_value_is_the_error_since_the_last_dump():
    team = _team("AENTD3", n_agents=3)
    team.learn(60)  # past learning_starts: the AEN is trained, so its estimate is not trivial
    model, spec = team.models["agent_2"], make_view_specs(team.env)["agent_2"]
    model.set_logger(configure(None, []))
    cb = AENErrorCallback(spec, window=4)
    cb.init_callback(model)
    cb.on_training_start({"log_interval": 2}, {})
    rng = np.random.default_rng(0)
    xs, trues = [], []

    def step(done: bool, episode_num: int) -> None:
        x = rng.uniform(-1, 1, size=spec.observation_space.shape).astype(np.float32)
        joint = {a: rng.uniform(-1, 1, size=(1,)).astype(np.float32) for a in team.agents}
        model._last_obs = x[None]
        model._episode_num = episode_num
        cb.update_locals({"joint_actions": joint, "dones": np.array([done])})
        cb.on_step()
        xs.append(x)
        trues.append(spec.partner_actions(joint))

    for _ in range(3):
        step(False, 0)
    step(True, 0)  # ends episode 1: no dump with log_interval=2
    assert "aen/mse_vs_true" not in model.logger.name_to_value
    step(False, 1)
    step(True, 1)  # ends episode 2: dump, over the last 4 steps (the window)
    estimate = model.estimate_partner_actions(np.stack(xs[-4:]))
    expected = float(np.mean((estimate - np.stack(trues[-4:])) ** 2))
    assert model.logger.name_to_value["aen/mse_vs_true"] == pytest.approx(expected, rel=1e-6)
    assert len(cb.observations) == len(cb.true_actions) == 0  # a new window starts
