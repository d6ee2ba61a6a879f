"""The one algorithm table (sb3_aen.registry) reaches every consumer: make_team, the workflows, the CLI,
the zoo and export; AEN-SAC is reachable from all of them through its registry line alone."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_aen import AENSAC, AENTD3, registry
from sb3_aen.envs.cooperative import parallel_env
from sb3_aen.multiagent import make_team, resolve_algorithm
from sb3_aen.workflows import config as cfgmod


def test_every_consumer_reads_the_registry():
    names = [spec.name for spec in registry.REGISTRY]
    assert list(cfgmod.ALGOS) == names
    for spec in registry.REGISTRY:
        assert cfgmod.ALGOS[spec.name]["kind"] == spec.kind and cfgmod.ALGOS[spec.name]["label"] == spec.label
        assert cfgmod.model_class(spec.name) is spec.load()
        assert (cfgmod.hyperparams_dir() / spec.preset).is_file(), spec.preset
    assert cfgmod.model_class("aen_sac") is AENSAC and cfgmod.model_class("itd3") is AENTD3
    assert resolve_algorithm("AENSAC") == (AENSAC, {})
    assert resolve_algorithm("itd3") == (AENTD3, {"independent": True})
    with pytest.raises(KeyError, match="aen_sac"):
        registry.get("nope")


@pytest.mark.parametrize("env", ["cooperative", "two_arm_lift"])
def test_aen_sac_preset_resolves(env):
    cfg = cfgmod.load_hyperparams("aen_sac", env)
    assert cfg.model_kwargs["ent_coef"] == "auto" and "policy_delay" not in cfg.model_kwargs


def test_make_team_builds_aen_sac_learners_that_train():
    team = make_team(parallel_env(), "AENSAC", seed=0, learning_starts=50, batch_size=32,
                     policy_kwargs={"net_arch": [16, 16]})
    assert all(isinstance(m, AENSAC) and m.has_aen for m in team.models.values())
    team.learn(120)
    assert all(m.num_timesteps == 120 for m in team.models.values())


def test_zoo_registers_aen_sac_as_a_team_facade():
    from sb3_aen.zoo.registration import ZOO_ALGOS, zoo_algorithms
    from sb3_aen.zoo.team_facade import AENTeam, team_facade

    algos = zoo_algorithms()
    assert ZOO_ALGOS == tuple(spec.name for spec in registry.REGISTRY)
    assert issubclass(algos["aen_sac"], AENTeam) and algos["aen_sac"].algorithm == "AENSAC"
    assert algos["aen_sac"] is team_facade("AENSAC") and algos["aen_td3"] is AENTeam


def test_export_knows_an_aen_sac_zip(tmp_path):
    from sb3_aen.export import algorithm_of_zip, export_policy

    team = make_team(parallel_env(), "AENSAC", seed=0, learning_starts=10_000, policy_kwargs={"net_arch": [16, 16]})
    team.learn(40)
    agent, model = next(iter(team.models.items()))
    model.save(tmp_path / "a.zip")
    assert algorithm_of_zip(tmp_path / "a.zip") is AENSAC
    out = export_policy(tmp_path / "a.zip", tmp_path / "exp", name=agent)
    assert (out / f"{agent}.onnx").is_file()
    obs = np.zeros((1, model.observation_space.shape[0]), dtype=np.float32)
    assert np.all(np.abs(model.predict(obs, deterministic=True)[0]) <= model.action_space.high)
