"""policy_kwargs critic_layer_norm=True: Linear -> LayerNorm -> activation in every hidden layer of the critics."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from torch import nn

from sb3_aen import AENTD3
from sb3_aen.common.compiled_update import compile_update_problem
from tests.test_aen_td3 import flat_params, make_model

th.set_num_threads(1)
NORMED = dict(net_arch=[32, 32], critic_layer_norm=True)


def _layers(q_net: nn.Module) -> list[str]:
    return [type(m).__name__ for m in q_net]


def test_every_hidden_layer_of_both_critics_and_their_targets_is_normalised():
    model = make_model(policy_kwargs=NORMED)
    for critic in (model.critic, model.critic_target):
        assert len(critic.q_networks) == 2
        for q_net in critic.q_networks:
            assert _layers(q_net) == ["Linear", "LayerNorm", "ReLU", "Linear", "LayerNorm", "ReLU", "Linear"]
    assert "LayerNorm" not in str(make_model().critic) and "LayerNorm" not in str(model.actor)
    # the first hidden layer's normalised pre-activations: mean 0, variance 1 per sample (LayerNorm starts at 1, 0)
    x = th.randn(64, model.critic.q_networks[0][0].in_features)
    with th.no_grad():
        h = model.critic.q_networks[0][1](model.critic.q_networks[0][0](x))
    assert th.allclose(h.mean(1), th.zeros(64), atol=1e-5) and th.allclose(h.var(1, unbiased=False), th.ones(64), atol=1e-3)


def test_it_trains_and_survives_the_zip(tmp_path):
    model = make_model(policy_kwargs=NORMED)
    before = flat_params(model.critic)
    model.learn(300)
    assert not th.equal(before, flat_params(model.critic))
    obs = th.as_tensor(np.random.default_rng(0).uniform(-1, 1, (16, *model.observation_space.shape)), dtype=th.float32)
    act = th.zeros(16, model.critic.q_networks[0][0].in_features - obs.shape[1])
    model.save(tmp_path / "m.zip")
    loaded = AENTD3.load(tmp_path / "m.zip")
    assert _layers(loaded.critic.q_networks[1])[1] == "LayerNorm"
    with th.no_grad():
        assert th.equal(model.critic(obs, act)[0], loaded.critic(obs, act)[0])


def test_compiled_step_and_bad_values_are_refused_by_name():
    # asked of the configuration itself: where no C++ compiler is, compile_update=True is refused before this
    assert compile_update_problem(make_model(policy_kwargs=NORMED)).startswith("critic_layer_norm=True")
    assert compile_update_problem(make_model()) is None
    with pytest.raises(ValueError, match="critic_layer_norm must be True or False"):
        make_model(policy_kwargs=dict(net_arch=[32], critic_layer_norm="yes"))
