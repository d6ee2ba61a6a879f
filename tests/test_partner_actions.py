"""What a learner knows of its partners: never their actions (the Coordinator alone knows those), and the
options that decide what the actor reads (``actor_view``) and what a^o the critics learn on
(``critic_partner_action``)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from gymnasium.wrappers import TransformObservation
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from torch.nn import functional as F

from sb3_aen import AENSAC, AENTD3
from sb3_aen.envs.cooperative import parallel_env
from sb3_aen.multiagent import make_team
from tests.fixed_partner_env import FixedPartnerEnv
from tests.test_aen_td3 import LAYOUT, make_model

th.set_num_threads(1)

OBSERVE = dict(partner_action_observation=dict(indices=[1], dt=0.1))
TINY = {"learning_starts": 40, "batch_size": 16, "buffer_size": 2_000, "policy_kwargs": {"net_arch": [16]}}


# --- no learner reads a partner's action ------------------------------------------------------------------
def _state(team) -> dict[str, list[np.ndarray]]:
    out = {}
    for agent, model in team.models.items():
        params = [p.detach().numpy().copy() for p in model.policy.parameters()]
        rb = model.replay_buffer
        n = rb.pos
        columns = [rb.observations[:n], rb.next_observations[:n], rb.actions[:n], rb.rewards[:n], rb.dones[:n]]
        if hasattr(rb, "partner_actions"):
            columns.append(rb.partner_actions[:n])
        out[agent] = params + columns
    return out


def _poison_partner_actions(team) -> None:
    """Every agent's step bookkeeping (its callbacks' locals included) gets NaN for its partners' actions."""
    record = team._record

    def poisoned(agent, st, step, joint_actions, *args, **kwargs):
        own_only = {a: (v if a == agent else np.full_like(v, np.nan)) for a, v in joint_actions.items()}
        return record(agent, st, step, own_only, *args, **kwargs)

    team._record = poisoned


@pytest.mark.parametrize(
    "algo,kwargs",
    [("AENTD3", {}), ("AENTD3", {"actor_view": "local"}), ("ITD3", {"actor_view": "local"}),
     ("AENSAC", {"actor_view": "local"})],
)
def test_no_learner_reads_a_partners_action(algo, kwargs):
    """Two runs of one seed, one of them with every partner action a learner could be handed replaced by NaN:
    the same weights, buffers and estimates, so training and rollout read only the agent's own view."""
    states = []
    for poison in (False, True):
        team = make_team(parallel_env(n_agents=3), algo, seed=3, **TINY, **kwargs)
        if poison:
            _poison_partner_actions(team)
        seen: list[tuple[dict, dict]] = []
        team.learn(120, agent_callbacks={"agent_1": _InfoRecorder(seen)})
        states.append(_state(team))
        if not poison:  # what the env hands a learner carries no partner action either
            _assert_no_partner_action_in(seen, partners=("agent_0", "agent_2"))
    assert states[0].keys() == states[1].keys()
    for agent in states[0]:
        for a, b in zip(states[0][agent], states[1][agent]):
            np.testing.assert_array_equal(a, b, err_msg=f"{algo} {agent} depends on a partner's action")


class _InfoRecorder(BaseCallback):
    """Keeps each step's infos the agent is handed, with the team's executed actions of that step."""

    def __init__(self, seen: list) -> None:
        super().__init__()
        self.seen = seen

    def _on_step(self) -> bool:
        joint = {a: np.array(v) for a, v in self.locals["joint_actions"].items()}
        self.seen.extend((dict(i), joint) for i in self.locals["infos"])
        return True


def _numbers(value) -> list[np.ndarray]:
    if isinstance(value, dict):
        return [x for v in value.values() for x in _numbers(v)]
    if isinstance(value, (list, tuple, np.ndarray, float, int, np.floating)):
        arr = np.asarray(value)
        return [arr.astype(np.float64).ravel()] if arr.dtype.kind in "fi" else []
    return []


def _assert_no_partner_action_in(seen: list[tuple[dict, dict]], partners: tuple[str, ...]) -> None:
    assert seen
    for info, joint in seen:
        for number in _numbers(info):
            for partner in partners:
                action = joint[partner].astype(np.float64).ravel()
                if number.size == action.size:
                    assert not np.allclose(number, action), f"an info entry equals {partner}'s action: {info}"


# --- actor_view through make_team ----------------------------------------------------------------------
def test_make_team_builds_local_actors_that_read_the_whole_view():
    team = make_team(parallel_env(n_agents=3), "AENTD3", seed=0, actor_view="local", **TINY)
    for model in team.models.values():
        n = model.observation_space.shape[0]
        assert model.actor_view == "local"
        assert model.policy.actor.features_extractor.indices == list(range(n))
        assert model.policy.aen.features_extractor.indices == list(model.layout.partner_indices)
    own = make_team(parallel_env(n_agents=3), "AENTD3", seed=0, **TINY)
    assert own.models["agent_0"].policy.actor.features_extractor.indices == list(own.models["agent_0"].layout.own_indices)


# --- critics on the observed partner action ------------------------------------------------------------
@pytest.fixture(scope="module")
def observed_model():
    model = make_model(learning_starts=10_000, critic_partner_action="observed", **OBSERVE)
    model.learn(200)
    return model


def test_observed_critic_learns_on_the_observed_action(observed_model):
    """One critic step equals an independent computation with a^o = the partner's observed action, and the
    actor's step uses the AEN's current estimate; the stored estimate is used by neither."""
    model = copy.deepcopy(observed_model)
    th.manual_seed(5)
    np.random.seed(5)
    batch = model.replay_buffer.sample(32)
    model.replay_buffer.sample = lambda *a, **k: batch  # type: ignore[method-assign]
    raw = model.replay_buffer
    assert batch.partner_state_change is not None
    observed = ((batch.next_observations[:, 1:2] - batch.observations[:, 1:2]) / 0.1 / 0.5).clamp(-1, 1)
    np.testing.assert_allclose(model.observed_partner_actions(batch).numpy(), observed.numpy(), atol=1e-6)
    assert not th.allclose(observed, batch.partner_actions)  # the stored estimate is something else

    reference = copy.deepcopy(model)
    th.manual_seed(9)
    target = reference.td_target(batch)
    q = reference.critic(batch.observations, th.cat([batch.actions, observed], dim=1))
    loss = sum(F.mse_loss(qj, target) for qj in q)
    reference.critic.optimizer.zero_grad()
    loss.backward()
    reference.critic.optimizer.step()

    model._n_updates = 0  # policy_delay 2: this step trains the critics only
    th.manual_seed(9)
    model.train(gradient_steps=1, batch_size=32)
    for a, b in zip(model.critic.parameters(), reference.critic.parameters()):
        th.testing.assert_close(a, b, rtol=0, atol=1e-7)
    critic_partner, actor_partner = model._update_partner_actions(batch)
    th.testing.assert_close(critic_partner, observed)
    with th.no_grad():
        th.testing.assert_close(actor_partner, model.aen(batch.observations))
    assert raw.observed_state_indices.tolist() == [1]


def test_observed_critic_round_trips_and_validates(tmp_path, observed_model):
    observed_model.save(tmp_path / "agent.zip")
    loaded = AENTD3.load(tmp_path / "agent.zip", env=FixedPartnerEnv())
    assert loaded.critic_partner_action == "observed"
    assert loaded.replay_buffer.observed_state_indices.tolist() == [1]
    with pytest.raises(ValueError, match="critic_partner_action='observed' needs partner_action_observation"):
        make_model(critic_partner_action="observed")
    with pytest.raises(ValueError, match="independent ablation"):
        make_model(critic_partner_action="observed", independent=True, **OBSERVE)
    with pytest.raises(ValueError, match="critic_partner_action must be one of"):
        make_model(critic_partner_action="true")
    paper = make_model()
    assert paper.critic_partner_action == "estimate" and paper.replay_buffer.observed_state_indices is None


def _small_units_env():
    """FixedPartnerEnv with positions in units of 5 m: VecNormalize then scales them by ~5."""
    env = FixedPartnerEnv()
    space = spaces.Box(-0.4, 0.4, shape=(2,), dtype=np.float32)
    return TransformObservation(env, lambda obs: (obs * SMALL).astype(np.float32), space)


SMALL = 0.2


@pytest.mark.parametrize("cls", [AENTD3, AENSAC])
def test_observed_action_is_read_from_the_raw_observations_under_vecnormalize(cls):
    env = VecNormalize(DummyVecEnv([_small_units_env]), norm_obs=True, norm_reward=False)
    model = cls(
        "MlpPolicy", env, observation_layout=LAYOUT, partner_action_space=FixedPartnerEnv().partner_action_space,
        learning_starts=10_000, batch_size=64, policy_kwargs=dict(net_arch=[16]), seed=0,
        aen_objective="observed", partner_action_observation=dict(indices=[1], dt=0.1 * SMALL),
    )
    model.learn(300)
    assert env.obs_rms.var[1] < 0.1  # the normalization really rescales the partner's state (by 1/sqrt(var))
    batch = model.replay_buffer.sample(64, env=env)
    got = model.observed_partner_actions(batch).numpy()[:, 0]
    # the truth: the fixed partner's action, read back from the raw stored positions
    rb = model.replay_buffer
    truth = np.clip((rb.next_observations[: rb.pos, 0, 1] - rb.observations[: rb.pos, 0, 1]) / (0.1 * SMALL) / 0.5, -1, 1)
    assert np.all(np.min(np.abs(got[:, None] - truth[None, :]), axis=1) < 1e-5)
    normalized = ((batch.next_observations[:, 1] - batch.observations[:, 1]) / (0.1 * SMALL) / 0.5).clamp(-1, 1)
    assert np.max(np.abs(normalized.numpy() - got)) > 0.2  # what reading the normalized observations would give


def test_independent_sac_error_names_its_own_ablation():
    env = FixedPartnerEnv()
    model = AENSAC("MlpPolicy", env, observation_layout=LAYOUT, partner_action_space=env.partner_action_space,
                   independent=True, learning_starts=10, policy_kwargs=dict(net_arch=[8]), seed=0)
    with pytest.raises(RuntimeError, match="independent SAC") as err:
        model.estimate_partner_actions(np.zeros(2, dtype=np.float32))
    assert "ITD3" not in str(err.value)
