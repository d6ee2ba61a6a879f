"""n-step returns for the AEN algorithms (issue 37 item 3): SB3's ``n_steps`` with the a^o bookkeeping.

The AEN buffer's n-step arithmetic must be SB3's ``NStepReplayBuffer``'s (same contents, same draws: same batch),
while a^o and the partners' observed state change stay those of step t; the critics' targets bootstrap with the
sampled gamma^k; and every AEN algorithm trains, saves and loads with it.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer

from sb3_aen.common.buffers import AENReplayBuffer
from sb3_aen.envs.cooperative import parallel_env as cooperative_env
from sb3_aen.multiagent import make_team


def _filled(n_steps: int, size: int = 64, rows: int = 50, seed: int = 0):
    obs_space = spaces.Box(-1, 1, (4,), np.float32)
    act_space = spaces.Box(-1, 1, (2,), np.float32)
    ours = AENReplayBuffer(size, obs_space, act_space, device="cpu", partner_action_dim=3, n_steps=n_steps, gamma=0.9)
    sb3 = NStepReplayBuffer(size, obs_space, act_space, device="cpu", n_steps=n_steps, gamma=0.9)
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, 4).astype(np.float32)
    for _ in range(rows):
        nxt = rng.uniform(-1, 1, 4).astype(np.float32)
        action, reward = rng.uniform(-1, 1, (1, 2)).astype(np.float32), np.array([rng.normal()], dtype=np.float32)
        done = np.array([rng.random() < 0.15])
        info = [{"TimeLimit.truncated": bool(done[0] and rng.random() < 0.5)}]
        a_o = rng.uniform(-1, 1, (1, 3)).astype(np.float32)
        ours.add(obs[None], nxt[None], action, reward, done, info, partner_actions=a_o)
        sb3.add(obs[None], nxt[None], action, reward, done, info)
        obs = rng.uniform(-1, 1, 4).astype(np.float32) if done[0] else nxt
    return ours, sb3


@pytest.mark.parametrize("wrapped", [False, True])  # rows < size, and a buffer that has wrapped around
def test_the_aen_buffers_n_step_batch_is_sb3s_plus_a_o_of_step_t(wrapped: bool) -> None:
    ours, sb3 = _filled(3, rows=90 if wrapped else 50)
    ours.observed_state_indices = np.array([1, 3])
    inds = np.arange(ours.buffer_size if wrapped else 50)
    np.random.seed(7)
    a = ours._get_samples(inds)
    np.random.seed(7)
    b = sb3._get_samples(inds)
    for name in ("observations", "actions", "next_observations", "dones", "rewards", "discounts"):
        np.testing.assert_array_equal(getattr(a, name).numpy(), getattr(b, name).numpy(), err_msg=name)
    assert (a.discounts.numpy() < 0.9 ** 2 + 1e-6).any()  # some rows sum fewer than 3 steps: an episode ended
    np.testing.assert_array_equal(a.partner_actions.numpy(), ours.partner_actions[inds, 0])
    change = ours.next_observations[inds, 0][:, [1, 3]] - ours.observations[inds, 0][:, [1, 3]]
    np.testing.assert_array_equal(a.partner_state_change.numpy(), change)  # one step, not n


def test_one_step_is_the_old_buffer() -> None:
    ours, _ = _filled(1)
    np.random.seed(3)
    batch = ours._get_samples(np.arange(50))
    assert batch.discounts is None


@pytest.mark.parametrize("algo", ["AENTD3", "AENSAC", "AENTQC", "AENCrossQ"])
def test_every_aen_algorithm_learns_saves_and_loads_with_n_step_returns(algo: str, tmp_path) -> None:
    if algo in ("AENTQC", "AENCrossQ"):
        pytest.importorskip("sb3_contrib")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        team = make_team(cooperative_env(shared_features=True), algo, seed=0, learning_starts=50, buffer_size=500,
                         batch_size=32, n_steps=3)
    assert not [w for w in caught if "is ignored because a custom" in str(w.message)]  # SB3's: not so here
    for model in team.models.values():
        assert model.replay_buffer.n_steps == 3 and model.replay_buffer.gamma == model.gamma
    team.learn(120)
    path = team.save(tmp_path / "team")
    from sb3_aen.multiagent import Coordinator

    loaded = Coordinator.load(path, cooperative_env(shared_features=True))
    assert all(m.n_steps == 3 for m in loaded.models.values())


def test_the_td3_target_bootstraps_with_the_sampled_discounts() -> None:
    team = make_team(cooperative_env(shared_features=True), "AENTD3", seed=1, learning_starts=20, buffer_size=500,
                     batch_size=16, n_steps=4, gamma=0.9)
    team.learn(60)
    model = team.models["agent_0"]
    np.random.seed(0)
    batch = model.replay_buffer.sample(16)
    th.manual_seed(5)
    target = model.td_target(batch)
    # the same target by hand: r + (1 - done) * gamma^k * min_j Q'_j(x', clip(pi'(x') + eps~), clip(e'(x')))
    th.manual_seed(5)
    with th.no_grad():
        noise = batch.actions.clone().normal_(0, model.target_policy_noise).clamp(-model.target_noise_clip,
                                                                                 model.target_noise_clip)
        nxt = (model.actor_target(batch.next_observations) + noise).clamp(-1, 1)
        partner = model.aen_target(batch.next_observations).clamp(-1, 1)
        q = th.cat(model.critic_target(batch.next_observations, model.policy.critic_input(nxt, partner)), dim=1)
        expected = batch.rewards + (1 - batch.dones) * batch.discounts * q.min(dim=1, keepdim=True).values
    th.testing.assert_close(target, expected)
    assert not th.allclose(batch.discounts, th.full_like(batch.discounts, 0.9))  # gamma^k, not gamma


def test_the_compiled_step_takes_n_step_returns_within_float_tolerance() -> None:
    weights = []
    for compiled in (False, True):
        team = make_team(cooperative_env(shared_features=True), "AENTD3", seed=0, learning_starts=50, buffer_size=500,
                         batch_size=32, n_steps=3, compile_update=compiled)
        team.learn(120)
        weights.append(th.cat([p.detach().flatten() for p in team.models["agent_0"].critic.parameters()]))
    assert (weights[0] - weights[1]).abs().max().item() < 1e-5  # measured 1.8e-7 after 70 updates
