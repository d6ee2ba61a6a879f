"""AEN-TQC (sb3-contrib's TQC + the AEN of AEN-TD3): its truncated TD target, stored estimate, AEN ascent, soft
updates, zip, and two paths a user reaches it by (make_team, the zoo); the CLI and export: tests/test_registry.py."""

from __future__ import annotations

import copy
import json
import zipfile

import numpy as np
import pytest
import torch as th

pytest.importorskip("sb3_contrib")

from sb3_aen import AENTQC
from tests.fixed_partner_env import FixedPartnerEnv
from tests.aen_family import LAYOUT, filled_model_fixture, flat_params, model_maker

th.set_num_threads(1)

# 2 critics of 5 quantiles, the 2 largest of each dropped: the target keeps the 6 smallest of the 10 pooled
N_CRITICS, N_QUANTILES, DROP = 2, 5, 2


make_model = model_maker(AENTQC, top_quantiles_to_drop_per_net=DROP,
                         policy_kwargs=dict(net_arch=[32, 32], n_quantiles=N_QUANTILES, n_critics=N_CRITICS))
filled_model = filled_model_fixture(make_model)






def _squashed_gaussian_sample(actor, obs: th.Tensor, seed: int) -> tuple[th.Tensor, th.Tensor]:
    """a ~ tanh(N(mean, std)) and log pi(a), written out (float64) from the actor's mean and log std."""
    with th.no_grad():
        mean, log_std, _ = actor.get_action_dist_params(obs)
    th.manual_seed(seed)
    eps = th.empty_like(mean).normal_().double()
    mean, log_std = mean.double(), log_std.double()
    a = th.tanh(mean + eps * log_std.exp())
    log_prob = (-0.5 * eps**2 - log_std - 0.5 * np.log(2 * np.pi)).sum(1) - th.log(1 - a**2 + 1e-6).sum(1)
    return a, log_prob


# --- the TD target -----------------------------------------------------------------------------------
def test_td_target_is_the_truncated_pooled_quantiles_of_the_target_critics_on_the_target_aen(model_and_batch):
    model, batch = model_and_batch
    alpha = 0.3
    th.manual_seed(7)
    y = model.td_target(batch, th.tensor(alpha))

    x_next = batch.next_observations
    a_next, log_prob = _squashed_gaussian_sample(model.policy.actor, x_next, seed=7)
    with th.no_grad():
        ao_next = model.policy.aen_target(x_next).clamp(-1, 1)
        critic_in = th.cat([a_next.float(), ao_next], dim=1)
        z = model.policy.critic_target(x_next, critic_in).double()  # (batch, critics, quantiles)
    assert z.shape == (32, N_CRITICS, N_QUANTILES)
    kept = th.sort(z.reshape(32, -1), dim=1).values[:, : N_CRITICS * (N_QUANTILES - DROP)]
    expected = batch.rewards.double() + (1 - batch.dones.double()) * model.gamma * (kept - alpha * log_prob[:, None])
    assert y.shape == (32, 6)
    th.testing.assert_close(y.double(), expected, rtol=1e-6, atol=1e-6)


def test_td_target_uses_the_target_aen_not_the_online_one(model_and_batch):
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
def test_every_step_trains_every_network_and_targets_move_by_tau(model_and_batch):
    model, _ = model_and_batch
    model.tau = 0.1
    nets = {name: getattr(model.policy, name) for name in ("actor", "aen", "critic")}
    pairs = [("critic", "critic_target"), ("aen", "aen_target")]
    for _ in range(2):
        before = {k: flat_params(v) for k, v in nets.items()}
        old_targets = {t: flat_params(getattr(model.policy, t)) for _, t in pairs}
        log_alpha = model.log_ent_coef.detach().clone()
        model.train(gradient_steps=1, batch_size=32)
        for k, v in nets.items():
            assert not th.equal(before[k], flat_params(v)), f"{k} must change on every gradient step"
        assert not th.equal(log_alpha, model.log_ent_coef.detach())
        for online, target in pairs:
            expected = 0.9 * old_targets[target] + 0.1 * flat_params(getattr(model.policy, online))
            th.testing.assert_close(flat_params(getattr(model.policy, target)), expected, rtol=1e-6, atol=1e-7)
    logged = model.logger.name_to_value
    for key in ("train/critic_loss", "train/actor_loss", "train/aen_loss", "train/ent_coef", "train/ent_coef_loss"):
        assert key in logged and np.isfinite(logged[key])


def test_aen_ascends_the_truncated_mean_of_the_quantiles_on_its_batch(model_and_batch):
    """The AEN's loss is minus the mean of the N (M - k) smallest pooled quantiles of Z(x, a^i, e(s^{-i})), not
    TQC's actor value (the mean of all of them); one step raises it."""
    model, batch = model_and_batch
    aen_before = copy.deepcopy(model.policy.aen)
    model.train(gradient_steps=1, batch_size=32)
    critic = model.policy.critic  # the AEN's step comes after the critic's: it saw the critic as it is now
    x, a_i = batch.observations, batch.actions
    with th.no_grad():

        def pooled(aen):
            return th.sort(critic(x, th.cat([a_i, aen(x)], 1)).reshape(32, -1), dim=1).values

        truncated_before = pooled(aen_before)[:, : N_CRITICS * (N_QUANTILES - DROP)].mean()
        all_before = pooled(aen_before).mean()
        logged = model.logger.name_to_value["train/aen_loss"]
        assert logged == pytest.approx(-float(truncated_before), rel=1e-6, abs=1e-7)
        assert abs(logged + float(all_before)) > 1e-3  # the test tells the two objectives apart
        assert pooled(model.policy.aen)[:, : N_CRITICS * (N_QUANTILES - DROP)].mean() > truncated_before


def test_too_many_dropped_quantiles_are_refused():
    with pytest.raises(ValueError, match="drops every quantile"):
        make_model(top_quantiles_to_drop_per_net=N_QUANTILES)


# --- the buffer stores the estimate made at collection time -------------------------------------------


# --- persistence ---------------------------------------------------------------------------------------
def test_zip_round_trip(tmp_path):
    model = make_model(learning_starts=20)
    model.learn(150)
    model.save(tmp_path / "agent.zip")
    loaded = AENTQC.load(tmp_path / "agent.zip")
    obs = np.random.default_rng(0).uniform(-1, 1, size=(64, 2)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    np.testing.assert_array_equal(model.estimate_partner_actions(obs), loaded.estimate_partner_actions(obs))
    for name in ("actor", "aen", "aen_target", "critic", "critic_target"):
        a, b = getattr(model.policy, name).state_dict(), getattr(loaded.policy, name).state_dict()
        assert a.keys() == b.keys() and all(th.equal(a[k], b[k]) for k in a), name
    sa, sb = model.aen.optimizer.state_dict(), loaded.aen.optimizer.state_dict()
    assert sa["state"].keys() == sb["state"].keys() and len(sa["state"]) > 0
    assert all(th.equal(sa["state"][k]["exp_avg"], sb["state"][k]["exp_avg"]) for k in sa["state"])
    assert th.equal(model.log_ent_coef.detach(), loaded.log_ent_coef.detach())
    assert loaded.top_quantiles_to_drop_per_net == DROP and loaded.critic.n_quantiles == N_QUANTILES
    assert loaded.layout == LAYOUT and loaded.partner_action_space == model.partner_action_space
    loaded.set_env(FixedPartnerEnv())
    loaded.learn(50, reset_num_timesteps=False)
    assert loaded.num_timesteps == 200


# --- a team of AENTQC learners: make_team, the zoo, export --------------------------------------------------
def test_make_team_and_zoo_train_an_aen_tqc_team(tmp_path):
    """``make_team(env, "AENTQC")`` trains; ``python -m sb3_aen.zoo train --algo aen_tqc`` trains a team on the
    cooperative bar-lift with the -params given. (The CLI on the lift and the ONNX export: tests/test_registry.py.)"""
    pytest.importorskip("rl_zoo3")
    from sb3_aen.envs.cooperative import parallel_env
    from sb3_aen.multiagent import make_team
    from sb3_aen.zoo import COOPERATIVE_LIFT_ID, AENTeam
    from sb3_aen.zoo.cli import main as zoo_main

    team = make_team(parallel_env(), "AENTQC", seed=0, learning_starts=50, batch_size=32,
                     policy_kwargs={"net_arch": [16, 16], "n_quantiles": 5})  # fmt: skip
    team.learn(80)
    assert all(isinstance(m, AENTQC) and m.has_aen and m.num_timesteps == 80 for m in team.models.values())

    logs = tmp_path / "logs"
    zoo_main(["train", "--algo", "aen_tqc", "--env", COOPERATIVE_LIFT_ID, "-f", str(logs), "-n", "100",
              "-params", "learning_starts:50", "batch_size:32", "policy_kwargs:dict(net_arch=[16],n_quantiles=5)",
              "--eval-freq", "-1", "--seed", "0", "--num-threads", "1"])  # fmt: skip
    run = logs / "aen_tqc" / "sb3_aen-CooperativeLift-v0_1"
    final = run / "sb3_aen-CooperativeLift-v0.zip"
    assert json.loads(zipfile.ZipFile(final).read("sb3_aen_team.json"))["algorithm"] == "AENTQC"
    zoo_team = AENTeam.load(final)
    assert all(isinstance(m, AENTQC) for m in zoo_team.models.values())
    assert all(m.num_timesteps == 100 and m.critic.n_quantiles == 5 for m in zoo_team.models.values())
