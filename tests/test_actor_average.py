"""actor_average_rate: a running average of the actor's weights acts deterministically; training is unchanged."""

from __future__ import annotations

import copy

import numpy as np
import onnxruntime as ort
import pytest
import torch as th

from sb3_aen import AENTD3
from sb3_aen.common.actor_average import use_online_actor
from sb3_aen.export import export_policy
from tests.test_aen_td3 import flat_params, make_model

th.set_num_threads(1)
RATE = 0.02


def test_training_is_unchanged_and_the_average_moves():
    plain = make_model()  # built and trained one after the other: the seed is set on the process's RNGs
    plain.learn(300)
    averaged = make_model(actor_average_rate=RATE)
    averaged.learn(300)
    for name in ("actor", "critic", "aen", "actor_target", "critic_target"):
        assert th.equal(flat_params(getattr(plain, name)), flat_params(getattr(averaged, name))), name
    assert plain.policy.actor_average is None
    average = flat_params(averaged.policy.actor_average)
    assert not th.equal(average, flat_params(averaged.actor))  # 250 gradient steps: the average lags behind


@pytest.fixture(scope="module")
def averaged_model():
    model = make_model(actor_average_rate=RATE, learning_starts=10_000)
    model.learn(200)  # a full buffer, no gradient step yet
    return model


def test_average_is_the_ema_of_the_actor_after_every_gradient_step(averaged_model):
    model = copy.deepcopy(averaged_model)
    expected = [p.detach().clone() for p in model.actor.parameters()]
    for p, q in zip(expected, model.policy.actor_average.parameters(), strict=True):
        assert th.equal(p, q)  # it starts as the actor (after actor_init_scale, when given)
    for _ in range(20):
        model.train(gradient_steps=1, batch_size=32)
        expected = [(1 - RATE) * e + RATE * p.detach() for e, p in zip(expected, model.actor.parameters(), strict=True)]
    for e, q in zip(expected, model.policy.actor_average.parameters(), strict=True):
        assert th.allclose(e, q, atol=1e-6, rtol=0)  # lerp against (1-r)e + r p: float rounding
    # three steps in one call count as three updates against the final weights
    before = [q.detach().clone() for q in model.policy.actor_average.parameters()]
    model.train(gradient_steps=3, batch_size=32)
    weight = 1 - (1 - RATE) ** 3
    for b, p, q in zip(before, model.actor.parameters(), model.policy.actor_average.parameters(), strict=True):
        assert th.allclose(b + weight * (p.detach() - b), q, atol=1e-6, rtol=0)  # lerp against (1-r)e + r p: float rounding


def _trained_apart(averaged_model):
    """A copy whose average and online actor clearly differ."""
    model = copy.deepcopy(averaged_model)
    for _ in range(30):
        model.train(gradient_steps=1, batch_size=32)
    obs = np.random.default_rng(0).uniform(-1, 1, (64, *model.observation_space.shape)).astype(np.float32)
    with th.no_grad():
        t = th.as_tensor(obs)
        online, average = model.actor(t).numpy(), model.policy.actor_average(t).numpy()
    assert np.abs(online - average).max() > 1e-4
    return model, obs, model.policy.unscale_action(online), model.policy.unscale_action(average)


def test_deterministic_actions_come_from_the_average_and_survive_the_zip(averaged_model, tmp_path):
    model, obs, online, average = _trained_apart(averaged_model)
    np.testing.assert_allclose(model.predict(obs, deterministic=True)[0], average, atol=1e-6)
    with th.no_grad():  # exploration's action (before its noise) is the online actor's
        np.testing.assert_allclose(model.policy._predict(th.as_tensor(obs), deterministic=False).numpy(),
                                   model.actor(th.as_tensor(obs)).numpy())
    model.save(tmp_path / "m.zip")
    loaded = AENTD3.load(tmp_path / "m.zip")
    assert loaded.actor_average_rate == RATE
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], average, atol=1e-6)
    assert use_online_actor(loaded) and not use_online_actor(loaded)
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], online, atol=1e-6)


def test_export_ships_the_average(averaged_model, tmp_path):
    model, obs, online, average = _trained_apart(averaged_model)
    folder = export_policy(model, tmp_path / "exported")
    onnx_file = next(folder.glob("*.onnx"))
    session = ort.InferenceSession(str(onnx_file), providers=["CPUExecutionProvider"])
    got = session.run(None, {session.get_inputs()[0].name: obs})[0]
    np.testing.assert_allclose(got, average, atol=1e-5)
    assert np.abs(got - online).max() > 1e-4


@pytest.mark.parametrize("rate", [0, -0.1, 1.5, "0.01", True, float("nan")])
def test_bad_rates_are_refused(rate):
    with pytest.raises(ValueError, match="actor_average_rate must be None"):
        make_model(actor_average_rate=rate)


def test_policy_kwargs_cannot_contradict_the_rate():
    with pytest.raises(ValueError, match="contradicts actor_average_rate"):
        make_model(policy_kwargs=dict(net_arch=[32, 32], actor_average=True))


def _train(tmp_path, algo, *settings):
    from sb3_aen.cli import main as cli_main

    out = tmp_path / f"run_{algo}"
    rc = cli_main(["train", "--algo", algo, "--env", "cooperative", "--timesteps", "60", "--out", str(out),
                   "--eval-freq", "0", "--no-progress-bar", "--set", "learning_starts=20", "batch_size=16", *settings])
    return rc, out


def test_cli_trains_with_the_average_and_refuses_it_where_it_does_not_apply(tmp_path, capsys):
    rc, out = _train(tmp_path, "aen_td3", "actor_average_rate=0.01")
    assert rc == 0
    model = AENTD3.load(out / "team" / "agent_0.zip")
    assert model.actor_average_rate == 0.01 and model.policy.actor_average is not None
    # the judges: the run's own actor (the average) by default, the online one on request
    from sb3_aen.workflows.evaluation import load_run_policy, make_eval_env, run_env_kwargs
    from sb3_aen.workflows.runs import read_run

    run = read_run(out)
    backend, kwargs = run_env_kwargs(run, None)
    env = make_eval_env(run, backend, kwargs)
    try:
        kept = load_run_policy(run, env)
        online = load_run_policy(run, env, "online")
        assert all(m.policy.actor_average is not None for m in kept.models.values())
        assert all(m.policy.actor_average is None and m.actor_average_rate == 0.01 for m in online.models.values())
        with pytest.raises(Exception, match="actor must be one of average, online"):
            load_run_policy(run, env, "target")
    finally:
        env.close()
    capsys.readouterr()
    rc, out = _train(tmp_path, "aen_td3", "actor_average_rate=2")
    assert rc == 2 and "actor_average_rate must be a finite number in (0, 1], got 2" in capsys.readouterr().err
    rc, out = _train(tmp_path, "td3", "actor_average_rate=0.01")  # centralized TD3 has no average
    assert rc == 2 and "actor_average_rate" in capsys.readouterr().err and not out.exists()
