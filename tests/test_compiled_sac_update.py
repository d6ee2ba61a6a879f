"""Issue 38: ``compile_update=True`` for AEN-SAC and AEN-TQC (sb3_aen.common.compiled_sac_update).

The step calls the learner's own loss methods, so what is checked is the order and the Adam around them: the pure
step run eagerly (``compiled=False``) against the normal ``train`` for each algorithm and option, then once through
``torch.compile`` on a real team and a zip round trip. The eager ``train`` itself now draws its reparametrisation
noise before the step (``squashed_sample``): checked bit for bit against SB3's ``action_log_prob`` here and
against the previous main by ``benchmarks/check_same_result.py`` (coop_aensac, coop_aensac_bc, coop_aentqc: same).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch as th

import sb3_aen
from sb3_aen.common import compiled_update
from sb3_aen.common.compiled_sac_update import CompiledSACUpdate
from sb3_aen.common.squashed_gaussian import draw_noise, squashed_sample
from sb3_aen.envs.cooperative import parallel_env
from sb3_aen.multiagent import make_team

th.set_num_threads(1)
SMALL = dict(learning_starts=60, batch_size=32, buffer_size=500, policy_kwargs=dict(net_arch=[16, 16]), seed=0)
NETWORKS = ("critic", "critic_target", "actor", "aen", "aen_target")
OPTIONS = {
    "default": {},
    "independent": dict(independent=True),
    "fixed alpha": dict(ent_coef=0.1),
    "bc, targets every 2nd step, 3-step returns": dict(actor_bc_weight=2.5, target_update_interval=2, n_steps=3),
}


def _weights(model) -> list[th.Tensor]:
    out = [p.detach().clone() for key in NETWORKS if getattr(model, key, None) is not None
           for p in getattr(model, key).parameters()]
    return out + ([model.log_ent_coef.detach().clone()] if model.ent_coef_optimizer is not None else [])


def _max_diff(a, b) -> float:
    wa, wb = _weights(a), _weights(b)
    assert len(wa) == len(wb)
    return max(float((x - y).abs().max()) for x, y in zip(wa, wb, strict=True))


@pytest.fixture(scope="module")
def filled():
    """``filled(algo, option)``: agent 0 of a team whose buffers hold 100 real transitions (no gradient step yet)."""
    cache: dict[tuple[str, str], object] = {}

    def get(algo: str, option: str):
        if (algo, option) not in cache:
            team = make_team(parallel_env(n_agents=2), algo, **{**SMALL, "learning_starts": 10_000, **OPTIONS[option]})
            team.learn(100)
            cache[algo, option] = team.models["agent_0"]
        return cache[algo, option]

    return get


@pytest.mark.parametrize("algo", ["AENSAC", "AENTQC"])
@pytest.mark.parametrize("option", list(OPTIONS))
def test_the_pure_step_is_the_eager_train(filled, algo, option):
    eager, pure = copy.deepcopy(filled(algo, option)), copy.deepcopy(filled(algo, option))
    before = _weights(pure)
    np.random.seed(3), th.manual_seed(3)
    eager.train(gradient_steps=6, batch_size=32)
    np.random.seed(3), th.manual_seed(3)
    losses = CompiledSACUpdate(pure, compiled=False).train(6, 32)
    assert max(float((x - y).abs().max()) for x, y in zip(before, _weights(pure), strict=True)) > 1e-3  # it trained
    assert _max_diff(eager, pure) < 1e-6
    learns_alpha = option != "fixed alpha"
    assert {key: len(values) for key, values in losses.items()} == {
        "critic": 6, "actor": 6, "aen": 0 if option == "independent" else 6, "ent_coef": 6,
        "ent_coef_loss": 6 if learns_alpha else 0}
    if learns_alpha:  # alpha moved as the eager one did, and Adam's state is the eager one
        assert pure.log_ent_coef.item() == pytest.approx(eager.log_ent_coef.item(), abs=1e-7)
    for key in ("critic", "actor", "aen"):
        if getattr(pure, key, None) is None:
            continue
        for p, q in zip(getattr(eager, key).parameters(), getattr(pure, key).parameters(), strict=True):
            a, b = getattr(eager, key).optimizer.state[p], getattr(pure, key).optimizer.state[q]
            assert float(a["step"]) == float(b["step"]) == 6
            assert th.allclose(a["exp_avg"], b["exp_avg"], atol=1e-7)
    assert pure._n_updates == eager._n_updates == 6


@pytest.mark.parametrize("algo", ["AENSAC", "AENTQC"])
def test_the_given_noise_is_sb3s_own_sample(filled, algo):
    """squashed_sample with the noise drawn first == SB3's action_log_prob from the same RNG state, bit for bit."""
    model = filled(algo, "default")
    obs = th.as_tensor(model.replay_buffer.observations[:32, 0])
    th.manual_seed(5)
    actions, log_prob = model.actor.action_log_prob(obs)
    th.manual_seed(5)
    mine, mine_log_prob = squashed_sample(model.actor, obs, draw_noise(actions))
    assert th.equal(actions, mine) and th.equal(log_prob, mine_log_prob)
    th.manual_seed(5)
    assert th.equal(squashed_sample(model.actor, obs, None)[1], log_prob)  # None: SB3's own (gSDE's path)


def test_what_the_step_does_not_cover_is_refused_by_name():
    env = parallel_env(n_agents=2)
    with pytest.raises(ValueError, match="use_sde=True"):
        make_team(env, "AENSAC", compile_update=True, use_sde=True, **SMALL)
    with pytest.raises(ValueError, match="aen_objective='observed'"):
        make_team(env, "AENTQC", compile_update=True, aen_objective="observed",
                  partner_action_observation=dict(indices=[1], dt=0.1), **SMALL)
    with pytest.raises(ValueError, match="critic_partner_action='observed'"):
        make_team(env, "AENSAC", compile_update=True, critic_partner_action="observed",
                  partner_action_observation=dict(indices=[1], dt=0.1), **SMALL)
    with pytest.raises(TypeError, match="compile_update must be True or False"):
        make_team(env, "AENTQC", compile_update=1, **SMALL)


@pytest.mark.skipif(compiled_update.compiler_problem() is not None, reason="torch.compile needs a C++ compiler")
@pytest.mark.parametrize("algo", ["AENSAC", "AENTQC"])
def test_a_compiled_team_trains_like_the_eager_one_and_round_trips(tmp_path, algo):
    """The real thing: torch.compile (about a minute of one core per algorithm), a team's learn, its zips."""
    teams = {}
    for flag in (False, True):
        team = make_team(parallel_env(n_agents=2), algo, compile_update=flag, **SMALL)
        team.learn(70)
        teams[flag] = team
    for agent, model in teams[True].models.items():
        assert isinstance(model.__dict__.get("_compiled_update"), CompiledSACUpdate)  # it ran the compiled step
        assert _max_diff(teams[False].models[agent], model) < 1e-5
    teams[True].save(tmp_path / "team")
    loaded = sb3_aen.Coordinator.load(tmp_path / "team", parallel_env(n_agents=2))
    for agent, model in loaded.models.items():
        assert model.compile_update is True
        assert "_compiled_update" not in model.__dict__
        assert _max_diff(teams[True].models[agent], model) == 0.0


def test_aen_crossq_says_why_it_has_no_compiled_step():
    pytest.importorskip("sb3_contrib")
    with pytest.raises(ValueError, match=r"compile_update=True does not cover batch-normalised networks .*Batch Renorm"):
        make_team(parallel_env(n_agents=2), "AENCrossQ", compile_update=True, **SMALL)
