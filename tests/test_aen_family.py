"""The behaviours every AEN algorithm shares, written once and run for AEN-TD3, AEN-SAC, AEN-TQC and AEN-CrossQ.

Each algorithm's own mathematics (its TD target, its update order) stays in tests/test_aen_<algo>.py.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest
import torch as th

from tests.aen_family import RecordEstimates, first_linear

th.set_num_threads(1)

# algorithm -> (its test module, whose make_model builds it; extra arguments for these tests)
FAMILY = {
    "AENTD3": ("tests.test_aen_td3", {}),
    "AENSAC": ("tests.test_aen_sac", {}),
    "AENTQC": ("tests.test_aen_tqc", {}),
    # CrossQ updates the AEN every policy_delay (3) critic steps; 1 makes it train within these 100 steps
    "AENCrossQ": ("tests.test_aen_crossq", {"policy_delay": 1}),
}


def make(algo: str, **kwargs):
    module, extra = FAMILY[algo]
    if algo in ("AENTQC", "AENCrossQ"):
        pytest.importorskip("sb3_contrib")
    return importlib.import_module(module).make_model(**{**extra, **kwargs})


@pytest.mark.parametrize("algo", list(FAMILY))
def test_stored_partner_action_is_the_collection_time_estimate(algo):
    model = make(algo, learning_starts=20, train_freq=1, gradient_steps=1)
    cb = RecordEstimates()
    model.learn(120, callback=cb)
    stored = model.replay_buffer.partner_actions[:120, 0]
    np.testing.assert_allclose(stored, np.concatenate(cb.expected), rtol=0, atol=1e-7)
    model.policy.set_training_mode(False)  # CrossQ's Batch Renorm: its running statistics
    with th.no_grad():
        now = model.policy.aen(th.as_tensor(model.replay_buffer.observations[:120, 0])).numpy()
    assert not np.allclose(now, stored)  # the AEN trained meanwhile: the stored values are not today's estimates
    assert first_linear(model.policy.critic.qf0).in_features == 2 + 1 + 1  # x, a^i, a^o


@pytest.mark.parametrize("algo", list(FAMILY))
def test_the_independent_ablation_has_no_aen_and_critics_without_a_partner_action(algo):
    model = make(algo, independent=True, learning_starts=20)
    assert model.aen is None and getattr(model, "aen_target", None) is None and not model.has_aen
    assert first_linear(model.policy.critic.qf0).in_features == 2 + 1  # x and a^i only
    model.learn(60)
    assert "train/aen_loss" not in model.logger.name_to_value
    with pytest.raises(RuntimeError, match=rf"independent ablation \({model.INDEPENDENT_LABEL}.*it has no AEN"):
        model.estimate_partner_actions(np.zeros(2, dtype=np.float32))
