"""Coordinator: views and layouts, lock-step SB3 semantics, callbacks, logs, determinism, errors, persistence."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from pettingzoo import ParallelEnv
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, StopTrainingOnMaxEpisodes

from sb3_aen.common.layout import ObservationLayout
from sb3_aen.envs.cooperative import parallel_env
from sb3_aen.multiagent import (
    AgentView,
    CentralizedEnv,
    Coordinator,
    TeamCheckpointCallback,
    TeamEvalCallback,
    TrainingInterrupted,
    evaluate_team,
    make_team,
    make_views,
)

th.set_num_threads(1)

try:
    from sb3_aen.aen_td3 import AENTD3
except ImportError:  # pragma: no cover - AENTD3 lands separately
    AENTD3 = None
needs_aentd3 = pytest.mark.skipif(AENTD3 is None, reason="sb3_aen.aen_td3.AENTD3 is not importable yet")

def tiny() -> dict:
    # a fresh dict each time: SB3 writes into policy_kwargs
    return {"learning_starts": 50, "batch_size": 32, "buffer_size": 5_000, "policy_kwargs": {"net_arch": [16]}}


def tiny_team(algo="TD3", seed=0, n_agents=2, **kwargs):
    return make_team(parallel_env(n_agents=n_agents), algo, seed=seed, **{**tiny(), **kwargs})


def params(team):
    return {a: [p.detach().clone() for p in m.policy.parameters()] for a, m in team.models.items()}


# -- views ------------------------------------------------------------------------------------------
def test_views_and_layouts_three_agents_with_shared():
    env = parallel_env(n_agents=3)
    views = make_views(env)
    v = views["agent_1"]
    assert isinstance(v, AgentView)
    assert v.observation_space.shape == (2 + 2 + 2 + 2,)  # own, two partners, shared (centre, tilt)
    assert v.spec_.partners == ("agent_0", "agent_2")
    assert v.observation_layout == ObservationLayout.consecutive(2, [2, 2], 2)
    assert v.partner_action_space.shape == (2,)
    obs, _ = env.reset(seed=0)
    x = v.spec_.observation(obs, env.shared_observation())
    np.testing.assert_array_equal(x[:2], obs["agent_1"])
    np.testing.assert_array_equal(x[2:4], obs["agent_0"])
    np.testing.assert_array_equal(x[4:6], obs["agent_2"])
    np.testing.assert_array_equal(x[6:], env.shared_observation())
    assert make_views(env, include_shared=False)["agent_0"].observation_space.shape == (6,)


def test_view_cannot_be_stepped():
    view = make_views(parallel_env())["agent_0"]
    with pytest.raises(RuntimeError, match="Coordinator"):
        view.step(np.zeros(1))
    with pytest.raises(RuntimeError, match="Coordinator"):
        view.reset()


def test_model_learn_outside_the_team_is_refused():
    team = tiny_team()
    with pytest.raises(RuntimeError, match=r"coordinator\.learn"):
        team.models["agent_0"].learn(10)


def test_centralized_env_is_the_joint_view():
    env = CentralizedEnv(parallel_env(n_agents=3))
    assert env.observation_space.shape == (3 * 2 + 2,)
    assert env.action_space.shape == (3,)
    obs, _ = env.reset(seed=0)
    obs, r, _, _, _ = env.step(np.zeros(3, dtype=np.float32))
    assert env.observation_space.contains(obs) and isinstance(r, float)


# -- clear errors -------------------------------------------------------------------------------------
def test_missing_and_extra_agents():
    env = parallel_env()
    views = make_views(env)
    m = TD3("MlpPolicy", views["agent_0"], **tiny())
    with pytest.raises(ValueError, match=r"missing \['agent_1'\]"):
        Coordinator(env, {"agent_0": m})
    m1 = TD3("MlpPolicy", views["agent_1"], **tiny())
    with pytest.raises(ValueError, match=r"extra \(unknown agents\) \['ghost'\]"):
        Coordinator(env, {"agent_0": m, "agent_1": m1, "ghost": m1})
    with pytest.raises(ValueError, match="share one model"):
        Coordinator(env, {"agent_0": m, "agent_1": m})


def test_mismatched_spaces():
    env = parallel_env()
    views = make_views(env)
    wrong_obs = TD3("MlpPolicy", make_views(parallel_env(n_agents=3))["agent_1"], **tiny())
    ok = TD3("MlpPolicy", views["agent_0"], **tiny())
    with pytest.raises(ValueError, match=r"agent 'agent_1'.*observation space"):
        Coordinator(env, {"agent_0": ok, "agent_1": wrong_obs})
    no_shared = TD3("MlpPolicy", make_views(env, include_shared=False)["agent_1"], **tiny())
    with pytest.raises(ValueError, match="shared features"):
        Coordinator(env, {"agent_0": ok, "agent_1": no_shared})
    # ... and that team works when the coordinator is told to leave the shared features out
    both = make_views(env, include_shared=False)
    Coordinator(env, {a: TD3("MlpPolicy", v, **tiny()) for a, v in both.items()}, include_shared=False)


def test_on_policy_is_not_supported():
    env = parallel_env()
    views = make_views(env)
    ppo = PPO("MlpPolicy", views["agent_1"], n_steps=64, batch_size=32)
    with pytest.raises(TypeError, match=r"on-policy.*not support"):
        Coordinator(env, {"agent_0": TD3("MlpPolicy", views["agent_0"], **tiny()), "agent_1": ppo})
    with pytest.raises(TypeError, match="on-policy"):
        make_team(env, "PPO")


class DiscreteEnv(ParallelEnv):
    metadata = {"name": "discrete"}
    possible_agents = ["a", "b"]

    def observation_space(self, agent):
        return spaces.Box(-1, 1, (2,))

    def action_space(self, agent):
        return spaces.Discrete(3)


def test_env_without_box_spaces():
    with pytest.raises(TypeError, match=r"action space of agent 'a'.*Box"):
        make_views(DiscreteEnv())
    with pytest.raises(TypeError, match="PettingZoo ParallelEnv"):
        make_views(object())


@needs_aentd3
def test_aentd3_layout_mismatch():
    env = parallel_env()
    views = make_views(env)
    v = views["agent_0"]
    wrong = ObservationLayout(own=(0, 2), partners=[(2, 4)], shared=[(4, 5), (5, 6)])
    m0 = AENTD3("MlpPolicy", v, observation_layout=wrong, partner_action_space=v.partner_action_space, **tiny())
    m1 = AENTD3("MlpPolicy", views["agent_1"], observation_layout=views["agent_1"].observation_layout,
                partner_action_space=views["agent_1"].partner_action_space, **tiny())
    with pytest.raises(ValueError, match="observation_layout"):
        Coordinator(env, {"agent_0": m0, "agent_1": m1})


# -- lock-step SB3 semantics -----------------------------------------------------------------------------
def test_lock_step_counters_buffers_and_train_schedule():
    env = parallel_env()
    views = make_views(env)
    models = {
        # different schedules: every step, and 2 gradient steps every 4 steps
        "agent_0": TD3("MlpPolicy", views["agent_0"], seed=0, **tiny()),
        "agent_1": SAC("MlpPolicy", views["agent_1"], seed=1, train_freq=4, gradient_steps=2, **tiny()),
    }
    team = Coordinator(env, models, seed=0)
    team.learn(200)
    assert team.num_timesteps == 200
    for m in models.values():
        assert m.num_timesteps == 200
        assert m.replay_buffer.size() == 200
    # SB3 trains once num_timesteps > learning_starts: steps 51..200 for agent_0 ...
    assert models["agent_0"]._n_updates == 150
    # ... and every 4th step for agent_1 (steps 52, 56, ..., 200), 2 gradient steps each
    assert models["agent_1"]._n_updates == 2 * len(range(52, 201, 4))
    # both buffers hold the same joint transitions, seen from each agent's view
    obs0 = models["agent_0"].replay_buffer.observations[:200, 0]
    obs1 = models["agent_1"].replay_buffer.observations[:200, 0]
    np.testing.assert_array_equal(obs0[:, :2], obs1[:, 2:4])
    np.testing.assert_array_equal(obs0[:, 4:], obs1[:, 4:])  # shared features
    # a second learn() continues the episode and the counters
    team.learn(50, reset_num_timesteps=False)
    assert team.num_timesteps == 250 and models["agent_0"].num_timesteps == 250


def test_terminal_observation_and_timeouts_reach_the_buffer():
    team = tiny_team(learning_starts=1000)  # random actions: many early terminations
    team.learn(300)
    buf = team.models["agent_0"].replay_buffer
    dones, timeouts = buf.dones[:300, 0], buf.timeouts[:300, 0]
    assert dones.sum() > 0
    eps = team.models["agent_0"]._episode_num
    assert eps == team._episode_num and eps >= dones.sum()
    # random bars tilt over (terminal, not timeouts) long before the 40-step horizon
    assert timeouts.sum() < dones.sum()
    assert len(team.models["agent_0"].ep_info_buffer) == eps


@pytest.mark.parametrize("algo", ["TD3", "AENTD3"])
def test_determinism_same_seed_bit_identical(algo):
    a, b, c = tiny_team(algo, seed=3), tiny_team(algo, seed=3), tiny_team(algo, seed=4)
    for t in (a, b, c):
        t.learn(150)
    pa, pb, pc = params(a), params(b), params(c)
    for agent in pa:
        for x, y in zip(pa[agent], pb[agent]):
            assert th.equal(x, y)
    assert any(not th.equal(x, y) for x, y in zip(pa["agent_0"], pc["agent_0"]))


def test_three_agent_team_runs():
    team = tiny_team("SAC", n_agents=3)
    team.learn(120)
    assert all(m.num_timesteps == 120 for m in team.models.values())
    assert team.models["agent_2"].observation_space.shape == (8,)


# -- callbacks, logs, progress bar -----------------------------------------------------------------------
class Recorder(BaseCallback):
    def __init__(self):
        super().__init__()
        self.events, self.keys = [], set()

    def _on_training_start(self):
        self.events.append("start")

    def _on_rollout_start(self):
        self.events.append("rollout_start")

    def _on_step(self):
        self.keys |= set(self.locals)
        return True

    def _on_training_end(self):
        self.events.append("end")


def test_agent_and_team_callbacks(tmp_path):
    team = tiny_team()
    per_agent = Recorder()
    team_level = Recorder()
    ckpt = CheckpointCallback(save_freq=60, save_path=str(tmp_path / "ckpt"), name_prefix="agent_0")
    team.learn(120, callback=team_level, agent_callbacks={"agent_0": [per_agent, ckpt]})
    assert per_agent.n_calls == 120 and per_agent.model is team.models["agent_0"]
    assert {"new_obs", "rewards", "dones", "infos", "actions"} <= per_agent.keys
    assert per_agent.events[0] == "start" and per_agent.events[-1] == "end"
    assert per_agent.events.count("rollout_start") == 120  # train_freq=1: one rollout per step, as in SB3
    assert team_level.model is team and team_level.n_calls == 120 and team_level.num_timesteps == 120
    assert {"joint_obs", "joint_actions", "rewards", "terminations", "truncations", "infos"} <= team_level.keys
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == ["agent_0_120_steps.zip", "agent_0_60_steps.zip"]
    assert TD3.load(tmp_path / "ckpt" / "agent_0_60_steps.zip").num_timesteps == 60
    with pytest.raises(ValueError, match="unknown agents"):
        team.learn(10, agent_callbacks={"nobody": per_agent})
    with pytest.raises(TypeError, match="agent_callbacks"):
        team.learn(10, callback={"agent_0": per_agent})


def test_stop_training_on_max_episodes_stops_the_team():
    team = tiny_team(learning_starts=1000)
    team.learn(10_000, agent_callbacks={"agent_1": StopTrainingOnMaxEpisodes(max_episodes=3)})
    assert team.models["agent_1"]._episode_num == 2  # as in SB3: the 3rd episode's last transition is not stored
    assert team.models["agent_0"]._episode_num == 3
    assert team.num_timesteps < 200


def test_team_callback_returning_false_stops():
    team = tiny_team()
    team.learn(1000, callback=lambda _locals, _globals: _locals["self"].num_timesteps < 25)
    assert team.num_timesteps == 25


def test_team_eval_callback_and_progress_bar(tmp_path):
    team = tiny_team()
    ev = TeamEvalCallback(parallel_env(), n_eval_episodes=2, eval_freq=50, log_path=tmp_path,
                          best_model_save_path=tmp_path / "best", verbose=0)
    team.learn(100, callback=ev, progress_bar=True)
    assert len(ev.evaluations_timesteps) == 2 and np.isfinite(ev.best_mean_reward)
    assert (tmp_path / "evaluations.npz").is_file()
    assert Coordinator.read_manifest(tmp_path / "best")["num_timesteps"] in (50, 100)


def test_team_checkpoint_callback(tmp_path):
    team = tiny_team()
    team.learn(100, callback=TeamCheckpointCallback(save_freq=40, save_path=tmp_path, save_replay_buffers=True))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["team_40_steps", "team_80_steps"]
    restored = Coordinator.load(tmp_path / "team_80_steps", parallel_env())
    assert restored.num_timesteps == 80 and restored.models["agent_1"].replay_buffer.size() == 80


def test_tensorboard_per_agent(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    algo = "AENTD3" if AENTD3 is not None else "TD3"
    team = tiny_team(algo, tensorboard_log=str(tmp_path))
    team.learn(300, log_interval=1, tb_log_name="coop")
    runs = sorted(p.name for p in tmp_path.iterdir())
    assert runs == ["coop_agent_0_1", "coop_agent_1_1"]
    acc = EventAccumulator(str(tmp_path / "coop_agent_1_1")).Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"rollout/ep_rew_mean", "train/critic_loss"} <= tags
    if AENTD3 is not None:
        assert "aen/mse_vs_true" in tags


class ZeroEstimateTD3(TD3):
    """A TD3 with a stub AEN that always estimates 0: its logged error is then the partner's mean squared action."""

    def estimate_partner_actions(self, observation):
        return np.zeros((len(observation), 1), dtype=np.float32)


def test_aen_error_is_measured_against_the_true_partner_actions(tmp_path):
    import pandas as pd
    from stable_baselines3.common.logger import configure

    env = parallel_env()
    views = make_views(env)
    models = {a: ZeroEstimateTD3("MlpPolicy", v, seed=k, **tiny()) for k, (a, v) in enumerate(views.items())}
    models["agent_0"].set_logger(configure(str(tmp_path), ["csv"]))
    team = Coordinator(env, models, seed=0)
    team.learn(150, log_interval=1)
    log = pd.read_csv(tmp_path / "progress.csv")
    partner_actions = models["agent_1"].replay_buffer.actions[:150, 0, 0]  # Box(-1, 1): buffer units == env units
    ends = np.flatnonzero(models["agent_0"].replay_buffer.dones[:150, 0]) + 1
    expected = [np.mean(partner_actions[a:b] ** 2) for a, b in zip(np.r_[0, ends[:-1]], ends)]
    np.testing.assert_allclose(log["aen/mse_vs_true"].to_numpy(), expected[: len(log)], rtol=1e-5)


@needs_aentd3
def test_aentd3_logs_aen_error(tmp_path):
    from stable_baselines3.common.logger import configure

    team = tiny_team("AENTD3")
    team.models["agent_1"].set_logger(configure(str(tmp_path), ["csv"]))
    team.learn(200, log_interval=1)
    import pandas as pd

    values = pd.read_csv(tmp_path / "progress.csv")["aen/mse_vs_true"].dropna()
    assert len(values) > 3 and np.all(np.isfinite(values)) and np.all(values >= 0)


# -- errors stop the team cleanly -------------------------------------------------------------------------
def test_exception_in_a_learner_propagates_unchanged():
    team = tiny_team()
    model = team.models["agent_1"]

    def broken_train(*args, **kwargs):
        raise FloatingPointError("critic diverged")

    model.train = broken_train
    handler_before = signal.getsignal(signal.SIGINT)  # not always the default: a background shell ignores SIGINT
    with pytest.raises(FloatingPointError, match="critic diverged") as info:
        team.learn(200)
    notes = " ".join(getattr(info.value, "__notes__", []))
    assert "while agent 'agent_1' (TD3) was training" in notes
    assert team.num_timesteps == 51  # first train after learning_starts
    assert signal.getsignal(signal.SIGINT) is handler_before  # the coordinator restored the caller's handler
    del model.train  # the team is usable again afterwards
    team.learn(20, reset_num_timesteps=False)
    assert model.num_timesteps == 71


def test_exception_in_the_env_propagates_unchanged():
    env = parallel_env()
    team = make_team(env, "TD3", seed=0, **tiny())
    real_step = env.step
    calls = {"n": 0}

    def step(actions):
        calls["n"] += 1
        if calls["n"] == 30:
            raise ConnectionError("simulator died")
        return real_step(actions)

    env.step = step
    with pytest.raises(ConnectionError, match="simulator died") as info:
        team.learn(100)
    assert "env.step()" in " ".join(getattr(info.value, "__notes__", []))
    assert all(m.num_timesteps == 29 for m in team.models.values())


# -- inference ------------------------------------------------------------------------------------------------
def test_predict_and_evaluate_team():
    team = tiny_team()
    env = parallel_env()
    obs, _ = env.reset(seed=0)
    actions = team.predict(obs, shared_obs=env.shared_observation())
    assert set(actions) == {"agent_0", "agent_1"}
    for a, act in actions.items():
        assert env.action_space(a).contains(act.astype(np.float32))
    # each agent acts on its own view: the same as calling its model on that view
    x1 = team.specs["agent_1"].observation(obs, env.shared_observation())
    np.testing.assert_array_equal(actions["agent_1"], team.models["agent_1"].predict(x1, deterministic=True)[0])
    with pytest.raises(ValueError, match="missing agents"):
        team.predict({"agent_0": obs["agent_0"]})
    result = evaluate_team(team, parallel_env(), n_episodes=3, seed=0)
    assert len(result.episode_returns) == 3 and result.success_rate is not None
    assert result.mean_return == pytest.approx(np.mean(result.episode_returns))
    with pytest.raises(ValueError, match="own env"):
        evaluate_team(team, team.env, 1)


# -- persistence --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("algo", ["TD3", pytest.param("AENTD3", marks=needs_aentd3)])
def test_save_load_resume(tmp_path, algo):
    team = tiny_team(algo)
    team.learn(120)
    path = team.save(tmp_path / "team", include_replay_buffers=True)
    manifest = json.loads((path / "manifest.json").read_text())
    assert manifest["agents"] == ["agent_0", "agent_1"]
    assert manifest["algorithm_names"] == {"agent_0": algo, "agent_1": algo}
    assert manifest["layouts"]["agent_1"] == team.specs["agent_1"].layout.to_dict()
    assert manifest["env"]["factory"] == "sb3_aen.envs.cooperative:parallel_env"
    assert manifest["env"]["kwargs"]["n_agents"] == 2
    assert {"stable_baselines3", "torch", "numpy"} <= set(manifest["versions"])
    assert sorted(p.name for p in path.iterdir()) == [
        "agent_0.zip", "agent_0_replay_buffer.pkl", "agent_1.zip", "agent_1_replay_buffer.pkl", "manifest.json"
    ]
    # each zip is an ordinary SB3 zip
    cls = type(team.models["agent_0"])
    assert cls.load(path / "agent_0.zip").num_timesteps == 120

    loaded = Coordinator.load(path)  # env rebuilt from the manifest's factory and kwargs
    before, after = params(team), params(loaded)
    for agent in before:
        for x, y in zip(before[agent], after[agent]):
            assert th.equal(x, y)
    assert loaded.num_timesteps == 120
    assert loaded.models["agent_1"].replay_buffer.size() == 120
    loaded.learn(40, reset_num_timesteps=False)
    assert loaded.num_timesteps == 160
    assert all(m.num_timesteps == 160 and m.replay_buffer.size() == 160 for m in loaded.models.values())

    with pytest.raises(ValueError, match="agents"):
        Coordinator.load(path, env=parallel_env(n_agents=3))
    with pytest.raises(FileNotFoundError, match="manifest"):
        Coordinator.load(tmp_path)


def test_save_is_never_half_written(tmp_path):
    team = tiny_team()
    team.learn(60)
    path = team.save(tmp_path / "team")
    good = Coordinator.read_manifest(path)

    def failing_save(*args, **kwargs):
        raise OSError("disk full")

    team.learn(10, reset_num_timesteps=False)
    team.models["agent_1"].save = failing_save
    with pytest.raises(OSError, match="disk full"):
        team.save(path)
    assert Coordinator.read_manifest(path) == good  # the previous checkpoint is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["team"]  # no temporary leftovers


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_leaves_resumable_checkpoint(tmp_path, signum):
    team = tiny_team()

    def send_signal(_locals, _globals):
        if _locals["self"].num_timesteps == 70:
            os.kill(os.getpid(), signum)
        return True

    term_before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(TrainingInterrupted) as info:
        team.learn(500, callback=send_signal, checkpoint_dir=tmp_path / "interrupted")
    assert info.value.signum == signum
    assert isinstance(info.value, KeyboardInterrupt)
    # the team stopped at the end of the joint step it was in, with a consistent checkpoint
    assert team.num_timesteps == 70
    assert signal.getsignal(signal.SIGTERM) == term_before
    resumed = Coordinator.load(Path(info.value.checkpoint_dir), parallel_env())
    assert resumed.num_timesteps == 70 and resumed.models["agent_0"].replay_buffer.size() == 70
    resumed.learn(30, reset_num_timesteps=False)
    assert resumed.models["agent_0"].num_timesteps == 100
