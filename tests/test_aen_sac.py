"""AEN-SAC (SAC + the AEN of AEN-TD3): its TD target, stored estimate, AEN ascent, soft updates, zip, learning."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_aen import AENSAC
from tests.fixed_partner_env import FixedPartnerEnv
from tests.aen_family import LAYOUT, filled_model_fixture, flat_params, model_maker
from tests.test_aen_td3 import _zero_action_return

th.set_num_threads(1)



make_model = model_maker(AENSAC)
filled_model = filled_model_fixture(make_model)






# --- the TD target -----------------------------------------------------------------------------------
def test_td_target_matches_independent_computation(model_and_batch):
    model, batch = model_and_batch
    alpha = th.tensor(0.3)
    th.manual_seed(7)
    y = model.td_target(batch, alpha)

    # Independent: the same standard-normal draw, then the squashed Gaussian and the equation with numpy.
    x_next = batch.next_observations
    with th.no_grad():
        mean, log_std, _ = model.actor.get_action_dist_params(x_next)
    th.manual_seed(7)
    eps = th.empty_like(mean).normal_().numpy().astype(np.float64)
    mean, log_std = mean.numpy().astype(np.float64), log_std.numpy().astype(np.float64)
    u = mean + eps * np.exp(log_std)
    a_next = np.tanh(u)
    log_prob = (-0.5 * eps**2 - log_std - 0.5 * np.log(2 * np.pi)).sum(1) - np.log(1 - a_next**2 + 1e-6).sum(1)
    with th.no_grad():
        ao_next = np.clip(model.policy.aen_target(x_next).numpy(), -1, 1)
        critic_in = th.as_tensor(np.concatenate([a_next, ao_next], axis=1), dtype=th.float32)
        q1, q2 = (q.numpy()[:, 0] for q in model.policy.critic_target(x_next, critic_in))
    soft_v = np.minimum(q1, q2) - 0.3 * log_prob
    expected = batch.rewards.numpy()[:, 0] + (1 - batch.dones.numpy()[:, 0]) * model.gamma * soft_v
    np.testing.assert_allclose(y.numpy()[:, 0], expected, rtol=1e-5, atol=1e-5)


def test_td_target_uses_target_aen_not_online(model_and_batch):
    model, batch = model_and_batch
    alpha = th.tensor(0.1)
    th.manual_seed(7)
    y0 = model.td_target(batch, alpha)
    with th.no_grad():
        for p in model.policy.aen.parameters():
            p.add_(1.0)
    th.manual_seed(7)
    assert th.equal(model.td_target(batch, alpha), y0)
    with th.no_grad():
        for p in model.policy.aen_target.parameters():
            p.add_(0.5)
    th.manual_seed(7)
    assert not th.allclose(model.td_target(batch, alpha), y0)


# --- updates ----------------------------------------------------------------------------------------
def test_every_step_trains_actor_aen_critic_and_entropy(model_and_batch):
    model, _ = model_and_batch
    nets = {name: getattr(model.policy, name) for name in ("actor", "aen", "critic", "critic_target", "aen_target")}
    for _ in range(2):
        before = {k: flat_params(v) for k, v in nets.items()}
        log_alpha = model.log_ent_coef.detach().clone()
        model.train(gradient_steps=1, batch_size=32)
        for k, v in nets.items():
            assert not th.equal(before[k], flat_params(v)), f"{k} must change on every gradient step"
        assert not th.equal(log_alpha, model.log_ent_coef.detach())


def test_aen_step_raises_min_q_on_its_batch(model_and_batch):
    """The AEN ascends min_j Q_j(x, a^i, e(s^{-i})), the value SAC's actor ascends."""
    model, batch = model_and_batch
    model.aen.optimizer.param_groups[0]["lr"] = 1e-4
    aen_before = copy.deepcopy(model.policy.aen)
    critic_before = copy.deepcopy(model.policy.critic)  # the critic moves too: judge on the one the AEN saw
    model.train(gradient_steps=1, batch_size=32)
    with th.no_grad():
        x, a_i = batch.observations, batch.actions

        def min_q(aen):
            return th.min(th.cat(critic_before(x, th.cat([a_i, aen(x)], 1)), 1), 1)[0].mean()

        assert min_q(model.policy.aen) > min_q(aen_before)


def test_targets_move_by_exactly_tau(model_and_batch):
    model, _ = model_and_batch
    model.tau = 0.1
    pairs = [("critic", "critic_target"), ("aen", "aen_target")]
    old_targets = {t: flat_params(getattr(model.policy, t)) for _, t in pairs}
    model.train(gradient_steps=1, batch_size=32)
    for online, target in pairs:
        expected = 0.9 * old_targets[target] + 0.1 * flat_params(getattr(model.policy, online))
        th.testing.assert_close(flat_params(getattr(model.policy, target)), expected, rtol=1e-6, atol=1e-7)


def test_losses_are_logged(model_and_batch):
    model, _ = model_and_batch
    model.train(gradient_steps=2, batch_size=32)
    logged = model.logger.name_to_value
    for key in ("train/critic_loss", "train/actor_loss", "train/aen_loss", "train/ent_coef", "train/ent_coef_loss"):
        assert key in logged and np.isfinite(logged[key])


# --- the buffer stores the estimate made at collection time -------------------------------------------

def test_actor_reads_only_own_state_and_critics_see_the_estimate():
    model = make_model()
    x, x_other = th.tensor([[0.2, -0.7]]), th.tensor([[0.2, 0.9]])
    with th.no_grad():
        assert th.equal(model.policy.actor(x, deterministic=True), model.policy.actor(x_other, deterministic=True))
        assert not th.equal(model.policy.aen(x), model.policy.aen(x_other))
    assert model.policy.critic.qf0[0].in_features == 2 + 1 + 1  # x, a^i, a^o



# --- persistence ---------------------------------------------------------------------------------------
def _assert_same_state(a: dict, b: dict, what: str) -> None:
    assert a.keys() == b.keys(), what
    for k in a:
        assert th.equal(a[k], b[k]), f"{what}.{k} differs after load"


@pytest.mark.parametrize("ent_coef", ["auto", 0.05])
def test_zip_round_trip(tmp_path, ent_coef):
    model = make_model(learning_starts=20, ent_coef=ent_coef)
    model.learn(150)
    model.save(tmp_path / "agent.zip")
    loaded = AENSAC.load(tmp_path / "agent.zip")
    obs = np.random.default_rng(0).uniform(-1, 1, size=(64, 2)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    np.testing.assert_array_equal(model.estimate_partner_actions(obs), loaded.estimate_partner_actions(obs))
    for name in ("actor", "aen", "aen_target", "critic", "critic_target"):
        _assert_same_state(getattr(model.policy, name).state_dict(), getattr(loaded.policy, name).state_dict(), name)
    sa, sb = model.aen.optimizer.state_dict(), loaded.aen.optimizer.state_dict()
    assert sa["state"].keys() == sb["state"].keys() and len(sa["state"]) > 0
    for k in sa["state"]:
        for field in ("exp_avg", "exp_avg_sq"):
            assert th.equal(sa["state"][k][field], sb["state"][k][field])
    if ent_coef == "auto":
        assert th.equal(model.log_ent_coef.detach(), loaded.log_ent_coef.detach())
        state = loaded.ent_coef_optimizer.state_dict()["state"]
        assert th.equal(state[0]["exp_avg"], model.ent_coef_optimizer.state_dict()["state"][0]["exp_avg"])
    else:
        assert float(loaded.ent_coef_tensor) == pytest.approx(0.05)
    assert loaded.layout == LAYOUT and loaded.partner_action_space == model.partner_action_space
    loaded.set_env(FixedPartnerEnv())
    loaded.learn(50, reset_num_timesteps=False)
    assert loaded.num_timesteps == 200


def test_bad_arguments():
    env = FixedPartnerEnv()
    with pytest.raises(ValueError, match="observation_layout"):
        AENSAC("MlpPolicy", env, partner_action_space=env.partner_action_space)
    with pytest.raises(ValueError, match="partner_action_space"):
        AENSAC("MlpPolicy", env, observation_layout=LAYOUT)
    with pytest.raises(ValueError, match="AENReplayBuffer"):
        make_model(replay_buffer_class=ReplayBuffer)
    with pytest.raises(ValueError, match="aen_objective"):
        make_model(aen_objective="magic")


# --- learning ------------------------------------------------------------------------------------------
def _learn_fixed_partner(seed: int) -> float:
    env = FixedPartnerEnv()
    model = make_model(
        env=env, learning_starts=200, batch_size=64, learning_rate=1e-3, policy_kwargs=dict(net_arch=[64, 64]), seed=seed
    )
    model.learn(3000)
    eval_env = FixedPartnerEnv()
    eval_env.reset(seed=1000 + seed)
    return evaluate_policy(model, eval_env, n_eval_episodes=20)[0]


# Measured here (one CPU core), seeds 0-5, 3000 steps, lr 1e-3, ent_coef auto: returns 35.8 / 36.4 / 34.7 /
# 36.9 / 37.5 / 37.3; acting 0 returns ~5, the maximum is 40. Thresholds as for AEN-TD3 (median > 25, min >
# baseline + 10): about 10 below the worst seed measured.
LEARNING_SEEDS = (0, 1, 2)


def test_aen_sac_learns_to_cooperate_with_a_fixed_partner():
    returns = [_learn_fixed_partner(seed=s) for s in LEARNING_SEEDS]
    baseline = _zero_action_return()
    assert np.median(returns) > max(25.0, baseline + 15.0), (returns, baseline)
    assert min(returns) > baseline + 10.0, (returns, baseline)
