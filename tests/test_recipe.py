"""preset_team(env, preset): the command line's recipe in Python (issue 39 item 1)."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_aen import preset_team
from sb3_aen.workflows.config import ConfigError, load_hyperparams
from sb3_aen.workflows.training import build_model

th.set_num_threads(1)

# what a model's recipe is made of (its weights are compared too)
SETTINGS = ("learning_rate", "buffer_size", "batch_size", "tau", "gamma", "policy_delay", "target_policy_noise",
            "target_noise_clip", "learning_starts", "train_freq", "gradient_steps", "actor_bc_weight", "actor_init_scale",
            "warmup_action_std", "actor_view", "independent", "observation_layout", "policy_kwargs", "seed")


def _recipe(model) -> dict:
    out = {key: getattr(model, key) for key in SETTINGS}
    out["action_noise"] = (type(model.action_noise).__name__, model.action_noise._sigma.tolist())
    out["warmup_policy"] = type(model.warmup_policy).__name__
    out["policy_class"] = type(model.policy).__name__
    return out


def _same_weights(a, b) -> bool:
    pa, pb = a.get_parameters(), b.get_parameters()
    return pa.keys() == pb.keys() and all(
        all(th.equal(x, y) for x, y in zip(pa[k].values(), pb[k].values(), strict=True))
        for k in pa if k == "policy")


@pytest.fixture(scope="module")
def cli_and_python_teams():
    cli_team, cli_env = build_model(load_hyperparams("aen_td3", "two_arm_lift"), "two_arm_lift", "mujoco", seed=0)
    python_team = preset_team("two_arm_lift", "aen_td3", seed=0)
    yield cli_team, python_team
    cli_env.close()
    python_team.env.close()


def test_python_and_cli_build_the_same_models(cli_and_python_teams):
    cli_team, python_team = cli_and_python_teams
    assert list(cli_team.models) == list(python_team.models)
    for agent, cli_model in cli_team.models.items():
        model = python_team.models[agent]
        assert type(model) is type(cli_model)
        assert _recipe(model) == _recipe(cli_model)
        assert _same_weights(model, cli_model)
    # and it is the holding recipe, not the classes' defaults (own-joint actors, no warm-up, no BC term)
    model = python_team.models["left"]
    assert model.actor_view == "local" and model.actor_bc_weight == 0.4 and model.warmup_policy is not None
    config = python_team.env.unwrapped.config
    want = load_hyperparams("aen_td3", "two_arm_lift").env_kwargs
    assert ",".join(config.shared_feature_names) == want["shared_features"]


def test_a_built_env_must_have_the_presets_settings(cli_and_python_teams):
    from sb3_aen.envs.two_arm_lift import parallel_env

    _, python_team = cli_and_python_teams
    team = preset_team(python_team.env, "aen_td3", seed=1)  # the preset's own env is accepted
    assert team.models["left"].actor_view == "local"
    env = parallel_env(shared_features=True)  # the old README's env: height and tilt, no gap
    try:
        with pytest.raises(ConfigError, match=r"not the aen_td3 preset's: shared_feature_names=\('height', 'tilt'\)"):
            preset_team(env, "aen_td3")
    finally:
        env.close()


def test_preset_overrides_and_refusals():
    team = preset_team("cooperative", "itd3", seed=0, learning_starts=123)
    model = team.models["agent_0"]
    coop = load_hyperparams("itd3", "cooperative")
    assert model.learning_starts == 123 and model.batch_size == coop.model_kwargs["batch_size"] and model.independent
    assert np.allclose(model.action_noise._sigma, coop.noise_std)
    with pytest.raises(ConfigError, match="contradicts preset='itd3'"):
        preset_team("cooperative", "itd3", algo="AENTD3")
    with pytest.raises(ConfigError, match="one centralized model, not a team"):
        preset_team("cooperative", "td3")
    with pytest.raises(KeyError, match="aen_td3"):
        preset_team("cooperative", "aen_td4")


def test_the_robosuite_backend_is_told_how_to_run_a_preset(tmp_path, capsys):
    from sb3_aen.cli import main as cli_main

    rc = cli_main(["train", "--algo", "aen_td3", "--backend", "robosuite", "--timesteps", "10", "--out", str(tmp_path / "r"),
                   "--eval-freq", "0", "--no-progress-bar"])
    err = capsys.readouterr().err
    assert rc == 2 and "add --set env_kwargs.physics=reference env_kwargs.init_noise=0" in err
    assert not (tmp_path / "r").exists()
