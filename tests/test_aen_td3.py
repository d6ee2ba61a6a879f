"""AEN-TD3's mathematics (paper section 2, Algorithm 1), its buffer, its zip round trip and its errors."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.noise import NormalActionNoise

from sb3_aen import AENTD3, ObservationLayout
from sb3_aen.aen_td3 import AENReplayBuffer
from tests.fixed_partner_env import FixedPartnerEnv, partner_policy
from tests.aen_family import LAYOUT, filled_model_fixture, flat_params, model_maker

th.set_num_threads(1)

make_model = model_maker(AENTD3)
filled_model = filled_model_fixture(make_model)


# --- the TD target -----------------------------------------------------------------------------------
def test_td_target_matches_independent_computation(model_and_batch):
    model, batch = model_and_batch
    th.manual_seed(7)
    y = model.td_target(batch)

    # Independent: the same noise draw, then the equation written out with numpy.
    th.manual_seed(7)
    noise = th.empty_like(batch.actions).normal_(0, model.target_policy_noise).numpy()
    noise = np.clip(noise, -model.target_noise_clip, model.target_noise_clip)
    with th.no_grad():
        x_next = batch.next_observations
        a_next = np.clip(model.policy.actor_target(x_next).numpy() + noise, -1, 1)
        ao_next = np.clip(model.policy.aen_target(x_next).numpy(), -1, 1)
        critic_in = th.as_tensor(np.concatenate([a_next, ao_next], axis=1))
        q1, q2 = (q.numpy() for q in model.policy.critic_target(x_next, critic_in))
    expected = batch.rewards.numpy() + (1 - batch.dones.numpy()) * model.gamma * np.minimum(q1, q2)
    np.testing.assert_allclose(y.numpy(), expected, rtol=1e-6, atol=1e-6)


def test_td_target_uses_target_aen_not_online(model_and_batch):
    model, batch = model_and_batch
    th.manual_seed(7)
    y0 = model.td_target(batch)
    with th.no_grad():
        for p in model.policy.aen.parameters():
            p.add_(1.0)  # perturbing the online AEN must not change y
    th.manual_seed(7)
    assert th.equal(model.td_target(batch), y0)
    with th.no_grad():
        for p in model.policy.aen_target.parameters():
            p.add_(0.5)
    th.manual_seed(7)
    assert not th.allclose(model.td_target(batch), y0)


# --- delayed updates, AEN ascent, soft updates --------------------------------------------------------
def test_actor_and_aen_change_only_every_dth_critic_update(model_and_batch):
    model, _ = model_and_batch
    model.policy_delay = 3
    nets = {name: getattr(model.policy, name) for name in ("actor", "aen", "critic", "actor_target", "aen_target")}
    for update in range(1, 7):
        before = {k: flat_params(v) for k, v in nets.items()}
        model.train(gradient_steps=1, batch_size=32)
        changed = {k: not th.equal(before[k], flat_params(v)) for k, v in nets.items()}
        assert changed["critic"], f"critic must change on every update (update {update})"
        delayed = update % 3 == 0
        for k in ("actor", "aen", "actor_target", "aen_target"):
            assert changed[k] == delayed, f"{k} changed={changed[k]} on critic update {update} with d=3"


def test_aen_step_raises_q1_on_its_batch(model_and_batch):
    model, batch = model_and_batch
    model.aen.optimizer.param_groups[0]["lr"] = 1e-4  # a small step: first-order ascent must show
    model._n_updates = 1  # the next update (2) is a delayed one with d = 2
    aen_before = copy.deepcopy(model.policy.aen)
    model.train(gradient_steps=1, batch_size=32)
    with th.no_grad():
        x, a_i = batch.observations, batch.actions
        q_before = model.critic.q1_forward(x, th.cat([a_i, aen_before(x)], 1)).mean()
        q_after = model.critic.q1_forward(x, th.cat([a_i, model.policy.aen(x)], 1)).mean()
    assert q_after > q_before


def test_targets_move_by_exactly_tau(model_and_batch):
    model, _ = model_and_batch
    model.tau = 0.1
    model._n_updates = 1
    pairs = [("critic", "critic_target"), ("actor", "actor_target"), ("aen", "aen_target")]
    old_targets = {t: flat_params(getattr(model.policy, t)) for _, t in pairs}
    model.train(gradient_steps=1, batch_size=32)
    for online, target in pairs:
        expected = 0.9 * old_targets[target] + 0.1 * flat_params(getattr(model.policy, online))
        th.testing.assert_close(flat_params(getattr(model.policy, target)), expected, rtol=1e-6, atol=1e-7)


def test_losses_are_logged(model_and_batch):
    model, _ = model_and_batch
    model._n_updates = 1
    model.train(gradient_steps=2, batch_size=32)
    logged = model.logger.name_to_value
    for key in ("train/critic_loss", "train/actor_loss", "train/aen_loss"):
        assert key in logged and np.isfinite(logged[key])


# --- the buffer stores the estimate made at collection time -------------------------------------------
def test_buffer_refuses_add_without_estimate():
    env = FixedPartnerEnv()
    buf = AENReplayBuffer(10, env.observation_space, env.action_space, partner_action_dim=1)
    obs = np.zeros((1, 2), dtype=np.float32)
    with pytest.raises(RuntimeError, match="a\\^o"):
        buf.add(obs, obs, np.zeros((1, 1)), np.zeros(1), np.zeros(1), [{}])


def test_estimate_partner_actions_is_in_partner_units():
    model = make_model()
    with th.no_grad():
        for p in model.policy.aen.mu[-2].parameters():
            p.fill_(10.0)  # saturate the tanh: the estimate must sit at the partners' bound
    est = model.estimate_partner_actions(np.array([0.3, 0.3], dtype=np.float32))
    assert est.shape == (1,)
    np.testing.assert_allclose(est, [0.5], atol=1e-5)


# --- ITD3 ablation -------------------------------------------------------------------------------------

def test_actor_reads_only_own_state():
    model = make_model()
    x = th.tensor([[0.2, -0.7]])
    x_other = th.tensor([[0.2, 0.9]])
    with th.no_grad():
        assert th.equal(model.policy.actor(x), model.policy.actor(x_other))
        assert not th.equal(model.policy.aen(x), model.policy.aen(x_other))


@pytest.mark.parametrize("independent", [False, True])
def test_local_actor_reads_the_whole_observation(tmp_path, independent):
    model = make_model(actor_view="local", independent=independent, learning_starts=20)
    assert model.policy.actor.features_extractor.indices == [0, 1]
    assert model.policy.actor.mu[0].in_features == 2
    x, x_other = th.tensor([[0.2, -0.7]]), th.tensor([[0.2, 0.9]])
    with th.no_grad():
        assert not th.equal(model.policy.actor(x), model.policy.actor(x_other))
        if not independent:  # the AEN still reads s^{-i} only
            assert model.policy.aen.features_extractor.indices == [1]
    model.learn(60)
    model.save(tmp_path / "agent.zip")
    loaded = AENTD3.load(tmp_path / "agent.zip")
    assert loaded.actor_view == "local" and loaded.policy.actor_view == "local"
    obs = np.random.default_rng(0).uniform(-1, 1, size=(16, 2)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])


def test_actor_view_errors():
    with pytest.raises(ValueError, match="actor_view must be one of"):
        make_model(actor_view="global")
    with pytest.raises(ValueError, match="contradicts"):
        make_model(actor_view="local", policy_kwargs=dict(net_arch=[32, 32], actor_view="own"))


# --- persistence ---------------------------------------------------------------------------------------
def test_zip_round_trip(tmp_path):
    model = make_model(learning_starts=20)
    model.learn(150)
    path = tmp_path / "agent.zip"
    model.save(path)
    loaded = AENTD3.load(path)  # no env: predict must still work
    obs = np.random.default_rng(0).uniform(-1, 1, size=(64, 2)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    np.testing.assert_array_equal(model.estimate_partner_actions(obs), loaded.estimate_partner_actions(obs))
    for name in ("aen", "aen_target", "critic", "actor_target"):
        a, b = getattr(model.policy, name).state_dict(), getattr(loaded.policy, name).state_dict()
        assert a.keys() == b.keys()
        for k in a:
            assert th.equal(a[k], b[k]), f"{name}.{k} differs after load"
    sa, sb = model.aen.optimizer.state_dict(), loaded.aen.optimizer.state_dict()
    assert sa["state"].keys() == sb["state"].keys() and len(sa["state"]) > 0
    for k in sa["state"]:
        for field in ("exp_avg", "exp_avg_sq"):
            assert th.equal(sa["state"][k][field], sb["state"][k][field])
    assert loaded.layout == LAYOUT
    assert loaded.partner_action_space == model.partner_action_space
    assert loaded.observation_layout == {"own": [[0, 1]], "partners": [[1, 2]], "shared": []}
    assert loaded.actor_view == "own" and loaded.policy.actor.features_extractor.indices == [0]


def test_load_continues_training(tmp_path):
    model = make_model(learning_starts=20)
    model.learn(100)
    model.save(tmp_path / "a.zip")
    loaded = AENTD3.load(tmp_path / "a.zip", env=FixedPartnerEnv())
    loaded.learn(50, reset_num_timesteps=False)
    assert loaded.num_timesteps == 150


class WiderEnv(FixedPartnerEnv):
    def __init__(self):
        super().__init__()
        self.observation_space = spaces.Box(-2.0, 2.0, shape=(3,), dtype=np.float32)


def test_load_against_other_spaces_fails_clearly(tmp_path):
    model = make_model()
    model.save(tmp_path / "a.zip")
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        AENTD3.load(tmp_path / "a.zip", env=WiderEnv())


# --- bad input -----------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("layout", "message"),
    [
        (dict(own=(0, 2), partners=[(1, 2)]), "overlap"),
        (dict(own=(0, 1), partners=[(1, 3)]), "out of range"),
        (dict(own=(0, 1), partners=[(1, 1)]), "empty"),
        (dict(own=(0, 1), partners=[]), "partners is empty"),
    ],
)
def test_bad_layouts_raise_value_error_naming_the_problem(layout, message):
    with pytest.raises(ValueError, match=message):
        make_model(observation_layout=ObservationLayout(**layout))


def test_layout_that_does_not_cover_the_observation():
    env = WiderEnv()
    with pytest.raises(ValueError, match="covers 2 of the observation's 3"):
        make_model(env=env)


def test_missing_layout_or_partner_space():
    env = FixedPartnerEnv()
    with pytest.raises(ValueError, match="observation_layout"):
        AENTD3("MlpPolicy", env, partner_action_space=env.partner_action_space)
    with pytest.raises(ValueError, match="partner_action_space"):
        AENTD3("MlpPolicy", env, observation_layout=LAYOUT)
    with pytest.raises(ValueError, match="bounded"):
        AENTD3("MlpPolicy", env, observation_layout=LAYOUT, partner_action_space=spaces.Box(-np.inf, np.inf, (1,)))


def test_bad_aen_objective():
    with pytest.raises(ValueError, match="aen_objective"):
        make_model(aen_objective="magic")
    with pytest.raises(ValueError, match="partner_action_observation"):
        make_model(aen_objective="observed")
    with pytest.raises(ValueError, match="entries"):
        make_model(aen_objective="observed", partner_action_observation=dict(indices=[0, 1], dt=0.1))


# --- learning ------------------------------------------------------------------------------------------
def _learn_fixed_partner(seed: int, **kwargs) -> tuple[float, float]:
    env = FixedPartnerEnv()
    model = make_model(
        env=env,
        learning_starts=200,
        batch_size=64,
        policy_kwargs=dict(net_arch=[64, 64]),
        seed=seed,
        action_noise=NormalActionNoise(np.zeros(1), 0.1 * np.ones(1)),
        **kwargs,
    )
    model.learn(3000)
    eval_env = FixedPartnerEnv()
    eval_env.reset(seed=1000 + seed)
    mean_return, _ = evaluate_policy(model, eval_env, n_eval_episodes=20)
    p = np.linspace(-1, 1, 101, dtype=np.float32)[:, None]
    aen_error = float(np.abs(model.estimate_partner_actions(np.hstack([p, p]))[:, 0] - partner_policy(p[:, 0])).mean())
    return mean_return, aen_error


def _zero_action_return() -> float:
    """The same evaluation episodes as :func:`_learn_fixed_partner`, acting 0: a baseline measured in the run."""
    env = FixedPartnerEnv()
    env.reset(seed=1000)
    total = 0.0
    for _ in range(20):
        env.reset()
        done = False
        while not done:
            _, r, term, trunc, _ = env.step(np.zeros(1, dtype=np.float32))
            total += r
            done = term or trunc
    return total / 20


# Several seeds and a baseline from the same run, not one seed's value: floating-point results differ
# between CPUs (one machine's seed 0 returned 29.6 where another's passed 32). Measured here, seeds 0-5,
# 3000 steps: returns 29.6 / 34.0 / 33.4 / 37.0 / 33.7 / 38.2 (q objective), 34.6-36.6 with AEN errors
# 0.012-0.013 (observed objective, seeds 0-4); acting 0 returns ~5, random play ~0, the maximum is 40.
LEARNING_SEEDS = (0, 1, 2)


def test_aen_td3_learns_to_cooperate_with_a_fixed_partner():
    returns = [_learn_fixed_partner(seed=s)[0] for s in LEARNING_SEEDS]
    baseline = _zero_action_return()
    assert np.median(returns) > max(25.0, baseline + 15.0), (returns, baseline)
    assert min(returns) > baseline + 10.0, (returns, baseline)


def test_observed_objective_estimates_the_partner():
    runs = [
        _learn_fixed_partner(seed=s, aen_objective="observed", partner_action_observation=dict(indices=[1], dt=0.1))
        for s in LEARNING_SEEDS
    ]
    returns, errors = zip(*runs)
    assert max(errors) < 0.05, errors  # of a +-0.5 action range
    assert np.median(returns) > max(25.0, _zero_action_return() + 15.0), returns


# --- exploration options -------------------------------------------------------------------------------
def test_gaussian_warmup_and_actor_init_scale(tmp_path):
    from sb3_aen import TD3

    for cls_kwargs in ({"cls": AENTD3}, {"cls": TD3}):
        cls = cls_kwargs["cls"]
        env = FixedPartnerEnv()
        extra = dict(observation_layout=LAYOUT, partner_action_space=env.partner_action_space) if cls is AENTD3 else {}
        model = cls("MlpPolicy", env, learning_starts=500, warmup_action_std=0.05, actor_init_scale=1e-3, seed=0, **extra)
        model.learn(400)
        warm = model.replay_buffer.actions[:400, 0, 0]
        assert 0.03 < warm.std() < 0.07  # not SB3's uniform warm-up (std 0.58 in [-1, 1] units)
        obs = np.random.default_rng(0).uniform(-1, 1, (32, 2)).astype(np.float32)
        assert np.abs(model.predict(obs, deterministic=True)[0]).max() < 0.01  # scaled-down actor acts near 0
        model.save(tmp_path / "m.zip")
        loaded = cls.load(tmp_path / "m.zip")
        np.testing.assert_array_equal(model.predict(obs)[0], loaded.predict(obs)[0])
    with pytest.raises(ValueError, match="warmup_action_std"):
        make_model(warmup_action_std=-1.0)


def test_warmup_policy_drives_the_warmup_and_is_not_saved(tmp_path):
    from sb3_aen import TD3

    seen = []

    def behaviour(obs):  # env units: half the partner's fixed-policy speed, read from the model's own obs
        seen.append(np.array(obs))
        return 0.5 * env.action_space.high * np.sign(obs[:, :1] + 1e-9)

    for cls in (AENTD3, TD3):
        env = FixedPartnerEnv()
        extra = dict(observation_layout=LAYOUT, partner_action_space=env.partner_action_space) if cls is AENTD3 else {}
        model = cls("MlpPolicy", env, learning_starts=300, warmup_action_std=0.01, seed=0, **extra)
        model.warmup_policy = behaviour
        seen.clear()
        model.learn(300)
        obs = model.replay_buffer.observations[:300, 0]
        expected = 0.5 * np.sign(obs[:, :1] + 1e-9)  # rescaled [-1, 1] units
        actions = model.replay_buffer.actions[:300, 0]
        np.testing.assert_allclose(actions, expected, atol=0.05)  # behaviour + N(0, 0.01)
        assert 0.002 < np.abs(actions - expected).mean() < 0.02  # the noise is there
        assert len(seen) == 300 and seen[0].shape == (1, 2)
        model.save(tmp_path / "m.zip")
        assert cls.load(tmp_path / "m.zip").warmup_policy is None  # code bound to an env is not pickled

    model = make_model(learning_starts=10)
    model.warmup_policy = lambda obs: np.zeros((1, 5))
    with pytest.raises(ValueError, match="warmup_policy returned"):
        model.learn(5)


def test_actor_bc_weight_pulls_the_actor_to_the_buffer_actions(tmp_path):
    """With a strong BC term the actor copies the (constant) behaviour of its buffer; TD3's loss alone does not,
    on the same data and seed (the fixed-partner task rewards acting like the partner, not 0.6)."""
    from sb3_aen import TD3

    def trained_actions(cls, weight):
        env = FixedPartnerEnv()
        extra = dict(observation_layout=LAYOUT, partner_action_space=env.partner_action_space) if cls is AENTD3 else {}
        model = cls("MlpPolicy", env, learning_starts=300, batch_size=64, warmup_action_std=0.01, actor_bc_weight=weight,
                    policy_kwargs=dict(net_arch=[32, 32]), seed=0, **extra)
        model.warmup_policy = lambda obs: np.full((1, 1), 0.6 * env.action_space.high[0])  # 0.6 in rescaled units
        model.learn(300)
        model.learning_starts = 0  # train on the warm-up data only, without collecting more of it
        model.train(gradient_steps=600, batch_size=64)
        obs = model.replay_buffer.observations[:300, 0]
        return model, model.policy.scale_action(model.predict(obs, deterministic=True)[0])

    for cls in (AENTD3, TD3):
        model, cloned = trained_actions(cls, 50.0)
        assert abs(float(np.mean(cloned)) - 0.6) < 0.1, cls
        _, unregularised = trained_actions(cls, None)
        assert abs(float(np.mean(unregularised)) - 0.6) > 0.2, cls
        model.save(tmp_path / "m.zip")
        assert cls.load(tmp_path / "m.zip").actor_bc_weight == 50.0
    with pytest.raises(ValueError, match="actor_bc_weight"):
        make_model(actor_bc_weight=-1.0)
