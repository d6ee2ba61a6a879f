"""Issue 26: the cheaper gradient step does SB3's arithmetic, bit for bit (sb3_aen.common.fast_update, the buffer)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import TD3 as SB3TD3
from stable_baselines3.common.utils import polyak_update
from torch import nn

import sb3_aen
from sb3_aen.common.buffers import AENReplayBuffer
from sb3_aen.common.fast_update import SoftUpdate, TrainingModeSwitch, set_training_mode, use_foreach_adam
from sb3_aen.envs.cooperative import parallel_env
from sb3_aen.multiagent import CentralizedEnv, make_team

SMALL = dict(learning_starts=50, batch_size=32, buffer_size=500, policy_kwargs=dict(net_arch=[16, 16]), seed=0)


def _tensors(seed: int, shapes=((4, 3), (4,), (2, 4))) -> list[th.Tensor]:
    g = th.Generator().manual_seed(seed)
    return [th.randn(s, generator=g) for s in shapes]


def test_soft_update_is_sb3_polyak_update_bit_for_bit():
    online, target, stats, stats_target = _tensors(0), _tensors(1), _tensors(2, ((5,),)), _tensors(3, ((5,),))
    ref_target, ref_stats = [t.clone() for t in target], [t.clone() for t in stats_target]
    update = SoftUpdate([(online, target)], [(stats, stats_target)])
    for tau in (0.005, 0.3, 0.005):
        update(tau)
        polyak_update(online, ref_target, tau)
        polyak_update(stats, ref_stats, 1.0)
    assert all(th.equal(a, b) for a, b in zip(target, ref_target, strict=True))
    assert all(th.equal(a, b) for a, b in zip(stats_target, ref_stats, strict=True))
    assert all(th.equal(a, b) for a, b in zip(stats_target, stats, strict=True))  # tau 1: a copy


def test_soft_update_refuses_mismatched_networks():
    with pytest.raises(ValueError, match="3 online tensors against 2 target"):
        SoftUpdate([(_tensors(0), _tensors(1)[:2])])


class _CountingTrain(nn.Linear):
    calls = 0

    def train(self, mode: bool = True):  # type: ignore[override]
        type(self).calls += 1
        return super().train(mode)


def test_training_mode_switch_sets_what_module_train_sets():
    net = nn.Sequential(nn.Linear(2, 3), nn.Sequential(nn.Dropout(0.5), nn.Linear(3, 1)))
    switch = TrainingModeSwitch([net])
    for mode in (False, True, False):
        switch(mode)
        assert all(m.training is mode for m in net.modules())
    assert switch.covers([net]) and not switch.covers([nn.Sequential(*net)])


def test_training_mode_switch_calls_a_modules_own_train():
    net = nn.Sequential(_CountingTrain(2, 2), nn.ReLU())
    before = _CountingTrain.calls
    TrainingModeSwitch([net])(False)
    assert _CountingTrain.calls == before + 1 and not any(m.training for m in net.modules())


def test_policy_training_mode_covers_actor_critic_and_aen_but_not_the_targets():
    team = make_team(parallel_env(n_agents=2), "AENTD3", **SMALL)
    policy = team.models["agent_0"].policy
    for mode in (True, False, True):
        policy.set_training_mode(mode)
        assert policy.training is mode
        for net in (policy.actor, policy.critic, policy.aen):
            assert all(m.training is mode for m in net.modules())
        for net in (policy.actor_target, policy.critic_target, policy.aen_target):
            assert not any(m.training for m in net.modules())  # SB3 keeps the targets in eval mode
    # a replaced network gets a new switch
    policy.set_training_mode(True)
    policy.aen = copy.deepcopy(policy.aen)
    policy.set_training_mode(False)
    assert not any(m.training for m in policy.aen.modules())
    set_training_mode(policy, [policy.actor], True)  # another set of roots: switched alone
    assert policy.actor.training and not policy.critic.training


def test_use_foreach_adam_keeps_explicit_choices():
    params = [nn.Parameter(th.zeros(2))]
    default, off, fused = th.optim.Adam(params), th.optim.Adam(params, foreach=False), th.optim.Adam(params, fused=True)
    use_foreach_adam([default, off, fused])
    assert default.param_groups[0]["foreach"] is True
    assert off.param_groups[0]["foreach"] is False
    assert fused.param_groups[0]["fused"] is True and not fused.param_groups[0]["foreach"]


def _flat_parameters(model) -> th.Tensor:  # type: ignore[no-untyped-def]
    return th.cat([p.detach().flatten() for p in model.policy.parameters()])


def test_sb3_aen_td3_trains_exactly_like_sb3_td3():
    """With its defaults sb3_aen.TD3 is SB3's TD3; its own train() (frozen critic for the actor's backward, foreach
    Adam, one soft update) must not change a bit of the result."""
    models = []
    for cls in (SB3TD3, sb3_aen.TD3):
        model = cls("MlpPolicy", CentralizedEnv(parallel_env(n_agents=2)), **SMALL)
        model.learn(200)
        models.append(model)
    assert th.equal(_flat_parameters(models[0]), _flat_parameters(models[1]))
    assert models[1].actor.optimizer.param_groups[0]["foreach"] is True


@pytest.mark.parametrize("algo", ["AENTD3", "AENSAC"])
def test_foreach_adam_gives_the_for_loop_result(algo):
    """The team trained with foreach Adam (the default now) equals one whose optimizers insist on the for-loop."""
    flats = []
    for optimizer_kwargs in ({}, {"foreach": False}):
        kwargs = {**SMALL, "policy_kwargs": {**SMALL["policy_kwargs"], "optimizer_kwargs": optimizer_kwargs}}
        team = make_team(parallel_env(n_agents=2), algo, **kwargs)
        team.learn(150)
        flats.append(th.cat([_flat_parameters(m) for m in team.models.values()]))
    assert th.equal(flats[0], flats[1])


@pytest.mark.parametrize("optimize_memory_usage", [False, True])
def test_buffer_sample_is_the_numpy_indexing_of_sb3(optimize_memory_usage):
    obs_space, act_space = spaces.Box(-1, 1, (5,), np.float32), spaces.Box(-1, 1, (2,), np.float32)
    buf = AENReplayBuffer(64, obs_space, act_space, device="cpu", n_envs=2, partner_action_dim=3,
                          optimize_memory_usage=optimize_memory_usage,
                          handle_timeout_termination=not optimize_memory_usage)
    rng = np.random.default_rng(0)
    for _ in range(80):  # wraps around
        buf.add(rng.normal(size=(2, 5)), rng.normal(size=(2, 5)), rng.normal(size=(2, 2)), rng.normal(size=2),
                rng.integers(0, 2, 2).astype(float), [{"TimeLimit.truncated": bool(rng.integers(0, 2))}] * 2,
                partner_actions=rng.normal(size=(2, 3)))
    buf.observed_state_indices = np.array([4, 1, 2])
    np.random.seed(3)
    got = buf.sample(16)
    np.random.seed(3)
    upper = buf.buffer_size if buf.full else buf.pos
    if optimize_memory_usage:  # SB3's draw for this variant
        inds = (np.random.randint(1, buf.buffer_size, size=16) + buf.pos) % buf.buffer_size
    else:
        inds = np.random.randint(0, upper, size=16)
    envs = np.random.randint(0, 2, size=16)
    nxt = buf.observations[(inds + 1) % 64, envs] if optimize_memory_usage else buf.next_observations[inds, envs]
    expected = {
        "observations": buf.observations[inds, envs],
        "actions": buf.actions[inds, envs],
        "next_observations": nxt,
        "dones": (buf.dones[inds, envs] * (1 - buf.timeouts[inds, envs])).reshape(-1, 1),
        "rewards": buf.rewards[inds, envs].reshape(-1, 1),
        "partner_actions": buf.partner_actions[inds, envs],
        "partner_state_change": nxt[:, [4, 1, 2]] - buf.observations[inds, envs][:, [4, 1, 2]],
    }
    for name, value in expected.items():
        tensor = getattr(got, name)
        assert tensor.dtype == th.float32 and tensor.shape == value.shape, name
        assert np.array_equal(tensor.numpy(), value.astype(np.float32)), name
