"""AEN-CrossQ (sb3-contrib's CrossQ + the AEN of AEN-TD3): the joint batch-renormalised forward with the AEN's
estimate in both halves, no target AEN, Batch Renorm modes, the policy delay, the AEN's ascent, the stored
estimate and the zip; the CLI on the lift and the ONNX export are in tests/test_registry.py."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch as th

pytest.importorskip("sb3_contrib")

from sb3_contrib.common.torch_layers import BatchRenorm1d

from sb3_aen import AENCrossQ
from tests.fixed_partner_env import FixedPartnerEnv
from tests.aen_family import LAYOUT, filled_model_fixture, flat_params, model_maker
from tests.test_aen_tqc import _squashed_gaussian_sample

th.set_num_threads(1)



make_model = model_maker(AENCrossQ, policy_kwargs=dict(net_arch=dict(pi=[32, 32], qf=[64, 64])))
filled_model = filled_model_fixture(make_model)


def renorm_steps(module: th.nn.Module) -> list[int]:
    """How many train-mode forwards each Batch Renorm layer of ``module`` has seen."""
    return [int(m.steps) for m in module.modules() if isinstance(m, BatchRenorm1d)]


def renorm_stats(module: th.nn.Module) -> th.Tensor:
    return th.cat([th.cat([m.ra_mean, m.ra_var]) for m in module.modules() if isinstance(m, BatchRenorm1d)])






# --- the joint forward: current and next half in one batch-renormalised critic call -------------------------
def test_joint_forward_matches_an_independent_computation(model_and_batch):
    model, batch = model_and_batch
    alpha = 0.3
    reference = copy.deepcopy(model.policy)  # the same weights and running statistics, before the forward
    initial_stats = renorm_stats(model.policy.critic)
    th.manual_seed(7)
    current, y = model.critic_forward(batch, th.tensor(alpha), batch.partner_actions)

    x, x_next = batch.observations, batch.next_observations
    actor, aen, critic = reference.actor.eval(), reference.aen.eval(), reference.critic.train()
    a_next, log_prob = _squashed_gaussian_sample(actor, x_next, seed=7)  # eval mode: running statistics
    with th.no_grad():
        ao_next = aen(x_next).clamp(-1, 1)  # the online AEN: CrossQ has no target networks
        joint_actions = th.cat([th.cat([batch.actions, batch.partner_actions], 1), th.cat([a_next.float(), ao_next], 1)])
        q = th.cat(critic(th.cat([x, x_next]), joint_actions), dim=1).double()  # batch statistics of all 64 rows
    q_now, q_next = q[:32], q[32:]
    expected = batch.rewards.double() + (1 - batch.dones.double()) * model.gamma * (
        q_next.min(dim=1, keepdim=True).values - alpha * log_prob[:, None]
    )
    th.testing.assert_close(y.double(), expected, rtol=1e-6, atol=1e-6)
    assert current.shape == (2, 32, 1) and not y.requires_grad and current.requires_grad
    th.testing.assert_close(current[:, :, 0].T.double(), q_now, rtol=1e-6, atol=1e-6)
    # one train-mode pass of the critic over the joint batch: its statistics moved as the reference's did (a' is
    # computed in float64 here, so the inputs agree to float32 rounding)
    th.testing.assert_close(renorm_stats(model.policy.critic), renorm_stats(critic), rtol=1e-6, atol=1e-6)
    assert not th.allclose(renorm_stats(model.policy.critic), initial_stats)
    assert renorm_steps(model.policy.critic) == renorm_steps(critic) == [1] * len(renorm_steps(critic))
    # and actor and AEN only read their running statistics
    assert set(renorm_steps(model.policy.actor) + renorm_steps(model.policy.aen)) == {0}


def test_the_target_reads_the_online_aen_and_there_is_no_target_aen(model_and_batch):
    model, batch = model_and_batch
    assert model.aen_target is None and model.policy.aen_target is None
    assert not any(key.startswith("aen_target") for key in model.policy.state_dict())
    assert not hasattr(model.policy, "critic_target") and not hasattr(model.policy, "actor_target")
    alpha = th.tensor(0.1)
    state = copy.deepcopy(model.policy.critic.state_dict())
    th.manual_seed(7)
    _, y0 = model.critic_forward(batch, alpha, batch.partner_actions)
    with th.no_grad():
        for p in model.policy.aen.parameters():
            p.add_(0.5)
    model.policy.critic.load_state_dict(state)  # undo the first forward's statistics update
    th.manual_seed(7)
    _, y1 = model.critic_forward(batch, alpha, batch.partner_actions)
    assert not th.allclose(y1, y0)  # e(s'^{-i}) of the online AEN entered the target


# --- updates ----------------------------------------------------------------------------------------
def test_batch_renorm_modes_and_the_policy_delay(model_and_batch):
    """Critic: one train-mode forward per step (the joint one). Actor and AEN: one each per policy_delay steps,
    for their own update (x' is evaluated in eval mode); their weights move only on those steps."""
    model, _ = model_and_batch
    assert model.policy_delay == 3 and model._n_updates == 0
    nets = {name: getattr(model.policy, name) for name in ("actor", "aen", "critic")}
    start = {k: flat_params(v) for k, v in nets.items()}
    model.train(gradient_steps=2, batch_size=32)
    assert set(renorm_steps(nets["critic"])) == {2}
    assert set(renorm_steps(nets["actor"]) + renorm_steps(nets["aen"])) == {0}
    assert th.equal(flat_params(nets["actor"]), start["actor"]) and th.equal(flat_params(nets["aen"]), start["aen"])
    assert not th.equal(flat_params(nets["critic"]), start["critic"])
    assert "train/aen_loss" not in model.logger.name_to_value
    model.train(gradient_steps=1, batch_size=32)  # the third update: actor, AEN and alpha step
    assert set(renorm_steps(nets["critic"])) == {3}
    assert set(renorm_steps(nets["actor"])) == {1} and set(renorm_steps(nets["aen"])) == {1}
    for name in ("actor", "aen"):
        assert not th.equal(flat_params(nets[name]), start[name]), f"{name} must change on the delayed step"
    logged = model.logger.name_to_value
    for key in ("train/critic_loss", "train/actor_loss", "train/aen_loss", "train/ent_coef", "train/ent_coef_loss"):
        assert key in logged and np.isfinite(logged[key])
    assert model.policy.aen.training is True  # set_training_mode(True) as CrossQ, its Batch Renorm back in eval mode
    assert not any(m.training for m in model.policy.aen.modules() if isinstance(m, BatchRenorm1d))


def test_aen_ascends_the_min_of_the_critics_in_eval_mode(model_and_batch):
    """The AEN's loss is -mean(min_j Q_j(x, a^i, e(s^{-i}))) with the critics on their running statistics and the
    AEN's forward on the batch's (train mode, as the actor's); one step raises that value."""
    model, batch = model_and_batch
    model.policy_delay = 1
    aen_before = copy.deepcopy(model.policy.aen)
    model.train(gradient_steps=1, batch_size=32)
    critic = copy.deepcopy(model.policy.critic).eval()  # the AEN's step comes after the critic's
    x, a_i = batch.observations, batch.actions
    with th.no_grad():

        def value(aen):
            estimate = copy.deepcopy(aen).train()(x)
            return th.cat(critic(x, th.cat([a_i, estimate], 1)), 1).min(dim=1).values.mean()

        before = value(aen_before)
        assert model.logger.name_to_value["train/aen_loss"] == pytest.approx(-float(before), rel=1e-6, abs=1e-7)
        assert value(model.policy.aen) > before


# --- the buffer stores the estimate made at collection time (in eval mode) ------------------------------

def test_a_team_of_aen_crossq_learners():  # the ablation: tests/test_aen_family.py
    from sb3_aen.envs.cooperative import parallel_env
    from sb3_aen.multiagent import make_team

    team = make_team(parallel_env(), "AENCrossQ", seed=0, learning_starts=50, batch_size=32,
                     policy_kwargs={"net_arch": [16, 16]})  # fmt: skip
    team.learn(80)
    assert all(isinstance(m, AENCrossQ) and m.has_aen and m.num_timesteps == 80 for m in team.models.values())


# --- persistence ---------------------------------------------------------------------------------------
def test_zip_round_trip(tmp_path):
    model = make_model(learning_starts=20, policy_delay=1)
    model.learn(150)
    model.save(tmp_path / "agent.zip")
    loaded = AENCrossQ.load(tmp_path / "agent.zip")
    obs = np.random.default_rng(0).uniform(-1, 1, size=(64, 2)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    np.testing.assert_array_equal(model.estimate_partner_actions(obs), loaded.estimate_partner_actions(obs))
    for name in ("actor", "aen", "critic"):
        a, b = getattr(model.policy, name).state_dict(), getattr(loaded.policy, name).state_dict()
        assert a.keys() == b.keys() and all(th.equal(a[k], b[k]) for k in a), name
    assert any("ra_mean" in k for k in loaded.policy.aen.state_dict())  # the AEN's Batch Renorm statistics
    assert renorm_steps(loaded.policy.aen) == renorm_steps(model.policy.aen) and set(renorm_steps(model.policy.aen)) == {130}
    assert loaded.aen_target is None
    sa, sb = model.aen.optimizer.state_dict(), loaded.aen.optimizer.state_dict()
    assert sa["state"].keys() == sb["state"].keys() and len(sa["state"]) > 0
    assert all(th.equal(sa["state"][k]["exp_avg"], sb["state"][k]["exp_avg"]) for k in sa["state"])
    assert sb["param_groups"][0]["betas"] == (0.5, 0.999)  # CrossQ's Adam, for the AEN too
    assert th.equal(model.log_ent_coef.detach(), loaded.log_ent_coef.detach())
    assert loaded.layout == LAYOUT and loaded.policy_delay == 1
    loaded.set_env(FixedPartnerEnv())
    loaded.learn(50, reset_num_timesteps=False)
    assert loaded.num_timesteps == 200


def test_bad_arguments():
    with pytest.raises(ValueError, match="policy_delay"):
        make_model(policy_delay=0)
    with pytest.raises(ValueError, match="observation_layout"):
        AENCrossQ("MlpPolicy", FixedPartnerEnv(), partner_action_space=FixedPartnerEnv().partner_action_space)
