"""sb3_aen.multiagent.sb3_rollout: the team loop's uses of SB3's private rollout members, in one place (issue 41).

Driven by hand on a single-agent env, the adapter's pieces must reproduce SB3's own ``learn`` (its
``collect_rollouts``) transition for transition and weight for weight; and the installed SB3 must not be newer than
the release the pieces were read against.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from packaging.version import Version
from stable_baselines3 import TD3
from stable_baselines3 import __version__ as sb3_version

from sb3_aen.multiagent import sb3_rollout

th.set_num_threads(1)
SETTINGS = dict(learning_starts=40, batch_size=16, buffer_size=500, policy_kwargs=dict(net_arch=[16]), seed=3,
                train_freq=(2, "step"))


def test_the_installed_sb3_is_the_one_the_pieces_were_read_against():
    assert Version(sb3_version) <= Version(sb3_rollout.CHECKED_AGAINST), (
        f"stable-baselines3 {sb3_version} is newer than {sb3_rollout.CHECKED_AGAINST}: read its "
        "OffPolicyAlgorithm.collect_rollouts and _setup_learn against sb3_aen/multiagent/sb3_rollout.py, then "
        "raise CHECKED_AGAINST")


def _by_hand(model, total: int, log_interval: int = 4) -> None:
    """The Coordinator's per-model loop (``_act``, ``_record``, ``_due_gradient_steps``) on the model's own env."""
    total, callback = sb3_rollout.setup_learn(model, total, None, True, "run")
    callback.on_training_start(locals(), globals())
    steps = episodes = 0
    model.policy.set_training_mode(False)
    callback.on_rollout_start()
    while model.num_timesteps < total:
        action, buffer_action = sb3_rollout.sample_action(model)
        new_obs, rewards, dones, infos = model.env.step(action)
        model.num_timesteps += 1
        steps += 1
        callback.update_locals(locals())
        assert callback.on_step()
        sb3_rollout.store_step(model, buffer_action, new_obs, rewards, dones, infos)
        if dones[0]:
            episodes += 1
            sb3_rollout.end_episode(model, log_interval)
        if sb3_rollout.rollout_complete(model, steps, episodes):
            callback.on_rollout_end()
            if model.num_timesteps > model.learning_starts:
                model.train(gradient_steps=model.gradient_steps, batch_size=model.batch_size)
            steps = episodes = 0
            model.policy.set_training_mode(False)
            callback.on_rollout_start()
    callback.on_training_end()


@pytest.mark.parametrize("algo", ["sb3", "sb3_aen"])
def test_the_pieces_run_sb3s_own_rollout(algo):
    cls = TD3
    if algo == "sb3_aen":
        from sb3_aen import TD3 as cls  # ours, with the exploration options
    reference = cls("MlpPolicy", gym.make("Pendulum-v1", max_episode_steps=30), **SETTINGS)
    reference.learn(100)
    mine = cls("MlpPolicy", gym.make("Pendulum-v1", max_episode_steps=30), **SETTINGS)
    _by_hand(mine, 100)
    n = reference.replay_buffer.size()
    assert n == mine.replay_buffer.size() == 100 and reference._n_updates == mine._n_updates > 0
    for field in ("observations", "actions", "rewards", "next_observations", "dones"):
        assert np.array_equal(getattr(reference.replay_buffer, field)[:n], getattr(mine.replay_buffer, field)[:n]), field
    for a, b in zip(reference.policy.parameters(), mine.policy.parameters(), strict=True):
        assert th.equal(a, b)
    assert reference._episode_num == mine._episode_num == 3


def _sb3_private_members() -> set[str]:
    """The private members of an SB3 off-policy model: its class's and a built instance's."""
    model = TD3("MlpPolicy", gym.make("Pendulum-v1"), learning_starts=10, buffer_size=100)
    model._setup_learn(10, None)
    return {name for name in [*dir(type(model)), *vars(model)] if name.startswith("_") and not name.startswith("__")}


def _private_reads_of_a_model(source: str, private: set[str]) -> list[str]:
    """``model._x`` / ``self.model._x`` in code (not in docstrings), ``_x`` one of SB3's ``private`` members."""
    import ast

    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and node.attr in private:
            owner = node.value
            if (isinstance(owner, ast.Name) and owner.id == "model") or (
                    isinstance(owner, ast.Attribute) and owner.attr == "model"):
                found.append(node.attr)
    return found


def test_the_team_loop_reaches_sb3s_private_members_only_through_the_adapter():
    from pathlib import Path

    private = _sb3_private_members()
    assert {"_sample_action", "_store_transition", "_setup_learn", "_last_obs", "_episode_num"} <= private
    package = Path(sb3_rollout.__file__).parent
    for path in sorted(package.glob("*.py")):
        if path.name != "sb3_rollout.py":
            assert _private_reads_of_a_model(path.read_text(), private) == [], path.name
    source = "model._sample_action(1)\nself.model._last_obs\n'model._x'\nmodel._estimate_scaled(x)"
    assert sorted(_private_reads_of_a_model(source, private)) == ["_last_obs", "_sample_action"]  # not ours
