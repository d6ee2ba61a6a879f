"""The one episode loop (sb3_aen.common.rollout) and the task-metrics accumulator (sb3_aen.workflows.episode_metrics):
each kind of policy on the cooperative env against a hand-written loop, the frames and the recorders, the
evaluation record, and TaskMetricsCallback's row equal to the rollout's row for the same episode."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from gymnasium.wrappers import TransformReward
from stable_baselines3 import TD3
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_aen.callbacks import TaskMetricsCallback
from sb3_aen.common.rollout import FrameRecorder, as_actor, rollout
from sb3_aen.envs.cooperative import CooperativeLiftEnv, parallel_env
from sb3_aen.multiagent import CentralizedEnv, make_team
from sb3_aen.workflows.evaluation import SUMMARY_KEYS, rollout_single, rollout_team
from sb3_aen.workflows.episode_metrics import EpisodeMetrics, measure_episode

th.set_num_threads(1)

NO_LEARNING = dict(learning_starts=10**6, buffer_size=500, policy_kwargs={"net_arch": [8]}, device="cpu")
COUNTERS = ("episode", "timesteps", "delta", "time_s")  # what the callback adds to the accumulator's row


class Scripted:
    """Both agents raise the bar at commands that keep it level (the slower actuator pushed harder)."""

    def __init__(self, env):
        self.env, self.resets = env, []

    def reset(self):
        self.resets.append((list(self.env.agents), self.env._t))

    def __call__(self, obs):
        return {a: np.array([0.3 / s], dtype=np.float32) for a, s in zip(self.env.possible_agents, self.env.speeds)}


def hand_loop(env, act, seed):
    """The reference: reset, step until any agent ends, sum the agents' mean rewards."""
    obs, _ = env.reset(seed=seed)
    total, length, infos, rewards = 0.0, 0, {}, []
    while True:
        obs, rew, terms, truncs, infos = env.step(act(obs))
        rewards.append(float(np.mean(list(rew.values()))))
        total += rewards[-1]
        length += 1
        if any(terms.values()) or any(truncs.values()):
            return total, length, infos, rewards, any(terms.values())


# -- one policy of each kind --------------------------------------------------------------------------------
@pytest.mark.parametrize("shared", [True, False])
def test_a_team_acts_on_its_own_views(shared):
    team = make_team(parallel_env(shared_features=shared), "TD3", seed=0, **NO_LEARNING)
    ref_env = parallel_env(shared_features=shared)

    def act(obs):
        so = ref_env.shared_observation() if shared else None
        return team.predict(obs, shared_obs=so)

    total, length, infos, _, terminated = hand_loop(ref_env, act, seed=4)
    episode = rollout(parallel_env(shared_features=shared), team, seed=4)
    assert (episode.episode_return, episode.length, episode.terminated) == (total, length, terminated)
    assert episode.infos == infos and episode.info == infos["agent_0"]


def test_one_model_on_the_joint_view_is_the_centralized_env():
    """The centralized baseline: the same model on the gymnasium view and on the PettingZoo env (JointView) plays
    the same episode, bit for bit."""
    model = TD3("MlpPolicy", CentralizedEnv(parallel_env()), seed=0, **NO_LEARNING)
    on_gym = rollout(CentralizedEnv(parallel_env()), model, seed=2)
    on_parallel = rollout(parallel_env(), model, seed=2)
    assert on_gym.length == on_parallel.length > 1
    assert on_gym.episode_return == on_parallel.episode_return
    assert on_gym.info == on_parallel.info and on_gym.terminated == on_parallel.terminated
    assert rollout_single(model, CentralizedEnv(parallel_env()), seed=2) == rollout_team(model, parallel_env(), seed=2)


def test_a_scripted_policy_is_reset_after_the_env_and_called_on_every_step():
    env = parallel_env(horizon=12)
    policy = Scripted(env)
    total, length, infos, _, _ = hand_loop(parallel_env(horizon=12), Scripted(parallel_env(horizon=12)), seed=1)
    episode = rollout(env, policy, seed=1)
    assert policy.resets == [(list(env.possible_agents), 0)]  # after env.reset(), before the first step
    assert (episode.episode_return, episode.length) == (total, length) and episode.truncated and not episode.terminated
    assert episode.info == infos["agent_0"] and episode.info["is_success"] in (True, False)


def test_max_steps_recorders_and_frames():
    class Counting(CooperativeLiftEnv):
        def render(self):
            return self._t

    class Log:
        def __init__(self):
            self.events = []

        def start(self, info):
            self.events.append("start")

        def step(self, reward, info, done):
            self.events.append(done)

    env = Counting(horizon=5)
    log, frames = Log(), FrameRecorder(env, every=2)
    episode = rollout(env, Scripted(env), seed=0, recorders=[log, frames])
    assert log.events == ["start", False, False, False, False, True] and episode.length == 5
    assert frames.frames == [0, 2, 4, 5]  # the reset, every 2nd step, the last
    frames = FrameRecorder(env, every=2)
    cut = rollout(env, Scripted(env), seed=0, recorders=[frames], max_steps=3)
    assert cut.length == 3 and not (cut.terminated or cut.truncated) and frames.frames == [0, 2]
    with pytest.raises(ValueError, match="every"):
        FrameRecorder(env, every=0)
    with pytest.raises(TypeError, match="cannot run"):
        as_actor(object(), env)


# -- metric rows ----------------------------------------------------------------------------------------------
def test_the_evaluation_record_counts_the_start_and_keeps_the_trajectory():
    env = parallel_env(horizon=12)
    _, length, infos, rewards, terminated = hand_loop(parallel_env(horizon=12), Scripted(parallel_env(horizon=12)), 3)
    record = measure_episode(Scripted(env), env, seed=3)
    assert set(record) == {*SUMMARY_KEYS, "heights", "tilts"}
    assert record["length"] == length and record["return"] == float(np.sum(rewards))
    assert len(record["heights"]) == len(record["tilts"]) == length + 1
    assert record["heights"][0] is None and record["tilts"][0] == 0.0  # the cooperative env's reset info is empty
    assert record["final_height"] == infos["agent_0"]["centre"] == record["heights"][-1]
    assert record["max_height"] == max(record["heights"][1:]) and record["max_tilt"] == max(record["tilts"])
    assert record["success"] == infos["agent_0"]["is_success"] and record["safety_stop"] is terminated
    assert record["max_gripper_dist_dev"] is None and record["peak_handle_force"] is None


def test_the_training_row_and_the_evaluation_record_agree_where_they_are_defined_alike():
    info0 = {"pot_height": 0.9, "tilt": 0.02, "gripper_dist_dev": 0.0}
    steps = [(0.5, {"pot_height": 0.91, "tilt": 0.01, "gripper_dist_dev": 0.001, "handle_force_max": 6.0}),
             (0.25, {"pot_height": 0.95, "tilt": 0.015, "gripper_dist_dev": 0.002, "handle_force_max": 7.0,
                     "safety_stop": False, "is_success": True, "sim_unstable": False})]
    metrics = EpisodeMetrics()
    metrics.start(info0)
    for reward, info in steps:
        metrics.step(reward, info)
    row, record = metrics.row(steps[-1][1], False), metrics.record(steps[-1][1], False)
    for key in ("length", "final_height", "max_height", "max_gripper_dist_dev", "safety_stop", "success",
                "peak_handle_force", "return", "mean_handle_force", "force_stop"):
        assert row[key] == record[key], key
    assert row == {"return": 0.75, "length": 2, "final_height": 0.95, "max_height": 0.95, "max_tilt": 0.015,
                   "max_gripper_dist_dev": 0.002, "safety_stop": False, "success": True, "sim_unstable": False,
                   "peak_handle_force": 7.0, "mean_handle_force": 6.5, "force_stop": False}
    assert record["max_tilt"] == 0.02 and record["tilts"] == [0.02, 0.01, 0.015]  # the start's tilt counts here


# -- TaskMetricsCallback's row is the rollout's row -------------------------------------------------------------
class _Actions(BaseCallback):
    """The executed actions of every step (a team's joint actions, or one model's VecEnv actions)."""

    def __init__(self):
        super().__init__()
        self.actions = []

    def _on_step(self):
        loc = self.locals
        self.actions.append(loc["joint_actions"] if "joint_actions" in loc else np.array(loc["actions"][0]))
        return True


class _Replay:
    def __init__(self, actions):
        self.actions, self.k = actions, 0

    def reset(self):
        self.k = 0

    def __call__(self, obs):
        self.k += 1
        return self.actions[self.k - 1]


def _rollout_row(env, actions, seed):
    metrics = EpisodeMetrics()
    episode = rollout(env, _Replay(actions), seed=seed, recorders=[metrics])
    return metrics.row(episode.info, episode.terminated)


def _without_counters(row):
    return {k: v for k, v in row.items() if k not in COUNTERS}


def test_task_metrics_row_of_a_team_is_the_rollout_row_of_the_same_episode():
    team = make_team(parallel_env(horizon=15), "AENTD3", seed=7, **NO_LEARNING)
    actions, metrics = _Actions(), TaskMetricsCallback()
    team.learn(15, callback=[actions, metrics])
    assert len(metrics.episodes) == 1
    assert _without_counters(metrics.episodes[0]) == _rollout_row(parallel_env(horizon=15), actions.actions, seed=7)


def test_task_metrics_row_of_one_model_is_the_rollout_row_of_the_same_episode():
    model = TD3("MlpPolicy", DummyVecEnv([lambda: CentralizedEnv(parallel_env(horizon=15))]), seed=5, **NO_LEARNING)
    actions, metrics = _Actions(), TaskMetricsCallback()
    model.learn(15, callback=[actions, metrics])
    assert len(metrics.episodes) == 1
    # SB3 seeds a DummyVecEnv's first reset with the model's seed (+ the env's index), and a VecEnv hands its
    # rewards over as float32: so does this env
    env = TransformReward(CentralizedEnv(parallel_env(horizon=15)), lambda r: float(np.float32(r)))
    row = _rollout_row(env, actions.actions, seed=5)
    assert _without_counters(metrics.episodes[0]) == row


def test_task_metrics_row_on_the_two_arm_lift_is_the_rollout_row_of_the_same_episode():
    """Every lift column (pot height, tilt, |d_t - d_0|, handle forces, sim_unstable) from the same code."""
    from sb3_aen.envs.two_arm_lift import parallel_env as lift_env

    team = make_team(lift_env(horizon=6, shared_features=True), "AENTD3", seed=0, warmup_action_std=0.2, **NO_LEARNING)
    actions, metrics = _Actions(), TaskMetricsCallback()
    team.learn(6, callback=[actions, metrics])
    row = _rollout_row(lift_env(horizon=6, shared_features=True), actions.actions, seed=0)
    assert row["peak_handle_force"] is not None and row["max_gripper_dist_dev"] is not None
    assert _without_counters(metrics.episodes[0]) == row
