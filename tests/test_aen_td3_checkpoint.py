"""AENTD3 zips saved before the AEN mixin (tests/data/aen_td3_pre_mixin_team: session 3's shipped AEN-TD3 team,
formerly checkpoints/aen_td3/team) load after it and predict the same.

tests/data/aen_td3_checkpoint_reference.npz was written by the code that saved those zips (before
``sb3_aen.common.aen_mixin`` existed): a fixed batch of 16 observations per agent, and for it the
deterministic action, the AEN's estimate, Q_1 / Q_2 of (x, pi(s^i), e(s^{-i})) and the same through the
target networks.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_aen import AENTD3
from sb3_aen.common.buffers import AENReplayBuffer

TEAM = Path(__file__).resolve().parent / "data" / "aen_td3_pre_mixin_team"
REFERENCE = Path(__file__).resolve().parent / "data" / "aen_td3_checkpoint_reference.npz"


@pytest.mark.parametrize("agent", ["left", "right"])
def test_checkpoint_saved_before_the_mixin_predicts_the_same(agent):
    ref = np.load(REFERENCE)
    model = AENTD3.load(TEAM / f"{agent}.zip", device="cpu")
    obs = ref[f"{agent}_obs"]
    assert model.num_timesteps == int(ref[f"{agent}_num_timesteps"])
    # pickled by its 0.1 name, sb3_aen.aen_td3.buffers.AENReplayBuffer (sb3_aen/aen_td3/_legacy_names.py)
    assert model.replay_buffer_class is AENReplayBuffer
    # saved before actor_view existed: loads as the paper's own-state actor
    assert model.actor_view == "own" and model.policy.actor.features_extractor.indices == list(range(6))
    np.testing.assert_allclose(model.predict(obs, deterministic=True)[0], ref[f"{agent}_action"], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(model.estimate_partner_actions(obs), ref[f"{agent}_estimate"], rtol=1e-5, atol=1e-6)
    with th.no_grad():
        x = th.as_tensor(obs)
        p = model.policy
        q = th.cat(p.critic(x, th.cat([p.actor(x), p.aen(x)], 1)), 1).numpy()
        q_target = th.cat(p.critic_target(x, th.cat([p.actor_target(x), p.aen_target(x)], 1)), 1).numpy()
    np.testing.assert_allclose(q, ref[f"{agent}_q"], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(q_target, ref[f"{agent}_q_target"], rtol=1e-5, atol=1e-5)
    assert model.aen.optimizer.state_dict()["state"], "the AEN's optimizer state must load too"
