"""Issue 26: ``compile_update=True`` (sb3_aen.common.compiled_update) runs the eager step's math.

The pure step is checked eagerly (``compiled=False``: the same function, no compiler) against the normal ``train``
for every covered learner and option, then once through ``torch.compile`` on a real team and a zip round trip.
Tolerances: the eager pure step reorders nothing but Adam's scalar products, 3e-8 after 30 steps when measured
(docs/benchmarks_update.md); compiled, inductor fuses and contracts, 1.3e-7 after 50 steps.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch as th

import sb3_aen
from sb3_aen.common import compiled_update
from sb3_aen.common.compiled_update import CompiledTD3Update, compile_update_problem
from sb3_aen.envs.cooperative import parallel_env
from sb3_aen.multiagent import CentralizedEnv, make_team

th.set_num_threads(1)
SMALL = dict(learning_starts=60, batch_size=32, buffer_size=500, policy_kwargs=dict(net_arch=[16, 16]), seed=0)
NETWORKS = ("critic", "critic_target", "actor", "actor_target", "aen", "aen_target")


def _weights(model) -> list[th.Tensor]:
    return [p.detach().clone() for key in NETWORKS if getattr(model, key, None) is not None
            for p in getattr(model, key).parameters()]


def _max_diff(a, b) -> float:
    wa, wb = _weights(a), _weights(b)
    assert len(wa) == len(wb)
    return max(float((x - y).abs().max()) for x, y in zip(wa, wb, strict=True))


@pytest.fixture(scope="module")
def filled():
    """``filled(kind)``: a learner whose buffer holds 100 real transitions of the cooperative env (no gradient step
    yet), built once per kind: agent 0 of an AENTD3 or ITD3 team, or a centralized sb3_aen.TD3."""
    cache: dict[str, object] = {}

    def get(kind: str):
        if kind not in cache:
            params = {**SMALL, "learning_starts": 10_000}
            if kind == "TD3":
                model = sb3_aen.TD3("MlpPolicy", CentralizedEnv(parallel_env(n_agents=2)), **params)
                model.learn(100)
            else:
                team = make_team(parallel_env(n_agents=2), kind, **params)
                team.learn(100)
                model = team.models["agent_0"]
            cache[kind] = model
        return cache[kind]

    return get


@pytest.mark.parametrize("kind", ["AENTD3", "ITD3", "TD3"])
@pytest.mark.parametrize("bc", [None, 2.5])
def test_the_pure_step_is_the_eager_train(filled, kind, bc):
    eager, pure = copy.deepcopy(filled(kind)), copy.deepcopy(filled(kind))
    eager.actor_bc_weight = pure.actor_bc_weight = bc
    assert (getattr(pure, "aen", None) is None) == (kind != "AENTD3")
    before = _weights(pure)
    np.random.seed(3), th.manual_seed(3)
    eager.train(gradient_steps=6, batch_size=32)  # three critic-only steps, three delayed ones
    np.random.seed(3), th.manual_seed(3)
    losses = CompiledTD3Update(pure, compiled=False).train(6, 32)
    assert max(float((x - y).abs().max()) for x, y in zip(before, _weights(pure), strict=True)) > 1e-3  # it trained
    assert _max_diff(eager, pure) < 1e-6
    assert len(losses["critic"]) == 6 and len(losses["actor"]) == 3
    assert len(losses["aen"]) == (3 if kind == "AENTD3" else 0)
    # Adam's state is the eager one: an eager step can follow, a zip saves it
    for key, steps in (("critic", 6), ("actor", 3), ("aen", 3)):
        if getattr(pure, key, None) is None:
            continue
        for p, q in zip(getattr(eager, key).parameters(), getattr(pure, key).parameters(), strict=True):
            a, b = getattr(eager, key).optimizer.state[p], getattr(pure, key).optimizer.state[q]
            assert float(a["step"]) == float(b["step"]) == steps
            assert th.allclose(a["exp_avg"], b["exp_avg"], atol=1e-7)
            assert th.allclose(a["exp_avg_sq"], b["exp_avg_sq"], rtol=1e-5, atol=1e-10)
    assert pure._n_updates == eager._n_updates


def test_the_learner_option_refuses_what_the_step_does_not_cover(monkeypatch):
    env = parallel_env(n_agents=2)
    with pytest.raises(ValueError, match="aen_objective='observed'"):
        make_team(env, "AENTD3", compile_update=True, aen_objective="observed",
                  partner_action_observation=dict(indices=[1], dt=0.1), **SMALL)
    with pytest.raises(ValueError, match="weight_decay"):
        make_team(env, "AENTD3", compile_update=True,
                  **{**SMALL, "policy_kwargs": dict(net_arch=[16, 16], optimizer_kwargs=dict(weight_decay=1e-4))})
    with pytest.raises(TypeError, match="compile_update must be True or False"):
        make_team(env, "AENTD3", compile_update="yes", **SMALL)
    monkeypatch.setattr(compiled_update.shutil, "which", lambda name: None)
    monkeypatch.delenv("CXX", raising=False)
    with pytest.raises(RuntimeError, match="C\\+\\+ compiler"):
        sb3_aen.TD3("MlpPolicy", CentralizedEnv(env), compile_update=True, **SMALL)


def test_every_covered_default_configuration_is_covered(filled):
    for kind in ("AENTD3", "ITD3", "TD3"):
        assert compile_update_problem(filled(kind)) is None
    observed = copy.copy(filled("AENTD3"))
    observed.critic_partner_action = "observed"
    assert "critic_partner_action" in compile_update_problem(observed)


@pytest.mark.skipif(compiled_update.compiler_problem() is not None, reason="torch.compile needs a C++ compiler")
def test_a_compiled_team_trains_like_the_eager_one_and_round_trips(tmp_path):
    """The real thing: torch.compile (about a minute of one core), a team's learn, its zips."""
    teams = {}
    for flag in (False, True):
        team = make_team(parallel_env(n_agents=2), "AENTD3", compile_update=flag, **{**SMALL, "learning_starts": 60})
        team.learn(70)
        teams[flag] = team
    for agent, model in teams[True].models.items():
        assert model.__dict__.get("_compiled_update") is not None  # it did run the compiled step
        assert _max_diff(teams[False].models[agent], model) < 1e-5
    teams[True].save(tmp_path / "team")
    loaded = sb3_aen.Coordinator.load(tmp_path / "team", parallel_env(n_agents=2))
    for agent, model in loaded.models.items():
        assert model.compile_update is True
        assert "_compiled_update" not in model.__dict__
        assert _max_diff(teams[True].models[agent], model) == 0.0


@pytest.mark.skipif(compiled_update.compiler_problem() is not None, reason="torch.compile needs a C++ compiler")
def test_the_cli_option_reaches_every_agent_and_its_zip(tmp_path):
    """``sb3-aen train --set compile_update=true``: the team trains through the compiled step and its zips say so;
    a ``--resume``-style load keeps it (an older zip, without the attribute, loads it as False)."""
    from sb3_aen.cli import main

    run = tmp_path / "run"
    assert main(["train", "--algo", "aen_td3", "--env", "cooperative", "--timesteps", "80", "--out", str(run),
                 "--eval-freq", "0", "--no-progress-bar", "--set", "learning_starts=60", "batch_size=32",
                 "buffer_size=500", "policy_kwargs=dict(net_arch=[16, 16])", "compile_update=true"]) == 0
    team = sb3_aen.Coordinator.load(run / "team", parallel_env(n_agents=2))
    assert {agent: model.compile_update for agent, model in team.models.items()} == {"agent_0": True, "agent_1": True}
    assert all(model._n_updates > 0 for model in team.models.values())
    older = copy.deepcopy(team.models["agent_0"])
    del older.__dict__["compile_update"]  # what a zip written before the option holds
    older.save(tmp_path / "older.zip")
    assert sb3_aen.AENTD3.load(tmp_path / "older.zip").compile_update is False


def test_zero_gradient_steps_log_no_loss(filled, monkeypatch):
    """``train(0)`` (SB3 never calls it, a user may) does nothing and logs no mean of nothing."""
    monkeypatch.setattr(compiled_update, "_compiled", lambda step=None: step or compiled_update._apply)
    model = copy.deepcopy(filled("AENTD3"))
    model.compile_update = True
    before = model._n_updates
    model.train(gradient_steps=0, batch_size=32)
    assert model._n_updates == before
    assert "train/critic_loss" not in model.logger.name_to_value
