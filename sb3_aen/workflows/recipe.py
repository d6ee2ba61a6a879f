"""A preset's whole recipe for a team built in Python: ``sb3_aen.preset_team(env, "aen_td3")`` (issue 39).

``sb3-aen train --algo aen_td3`` reads ``sb3_aen/presets/aen_td3.yml``: the model's hyperparameters, the
exploration noise (built per agent), the scripted warm-up bound to the env's scene, and the env's settings.
:func:`preset_team` applies exactly that to a team in Python, through the same two functions the command line's
:class:`~sb3_aen.workflows.learners.TeamLearner` calls (:func:`preset_agent_kwargs`, :func:`attach_scripted_warmup`),
so the two paths cannot drift apart (``tests/test_recipe.py`` compares the models they build, weights included).

The env is a name (``"two_arm_lift"``, ``"cooperative"``: built with the preset's env settings) or a built
PettingZoo env, whose settings must then be the preset's: a team trained on other settings than the ones the
results were measured on is refused with the differing settings named, not trained silently.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from sb3_aen import registry
from sb3_aen.envs.cooperative import CooperativeLiftEnv
from sb3_aen.multiagent import make_team
from sb3_aen.workflows.config import ENVS, ConfigError, ResolvedConfig, load_hyperparams
from sb3_aen.workflows.run_envs import make_parallel_env

# settings of the lift env that say how it is watched or seeded, not what the task is
_NOT_THE_TASK = {"seed", "render_mode", "render_width", "render_height", "camera", "extra"}


def env_name_of(env: Any) -> str:
    """``"two_arm_lift"`` or ``"cooperative"`` for one of sb3-aen's PettingZoo envs (ConfigError otherwise)."""
    base = getattr(env, "unwrapped", env)
    if isinstance(base, CooperativeLiftEnv):
        return "cooperative"
    from sb3_aen.envs.two_arm_lift.env import TwoArmLiftParallelEnv  # heavy: MuJoCo, for the lift only

    if isinstance(base, TwoArmLiftParallelEnv):
        return "two_arm_lift"
    raise ConfigError(
        f"the presets hold settings for sb3-aen's envs ({', '.join(ENVS)}), not for {type(base).__name__}; "
        "for your own env pass the constructor arguments to sb3_aen.make_team"
    )


def preset_config(preset: str, env: str, overrides: Mapping[str, Any] | None = None) -> ResolvedConfig:
    """The preset ``preset`` (a registry name: ``aen_td3``, ``itd3``, ``aen_sac``, ...) for ``env``, interpreted."""
    spec = registry.get(preset)
    if spec.kind != registry.TEAM:
        raise ConfigError(f"preset {preset!r} trains one centralized model, not a team: use sb3-aen train --algo {spec.name}")
    return load_hyperparams(spec.name, env, overrides=overrides)


def check_env_settings(env: Any, env_name: str, cfg: ResolvedConfig) -> None:
    """Refuse a built env whose task settings are not the preset's (naming each one that differs)."""
    if env_name == "two_arm_lift":
        from sb3_aen.envs.two_arm_lift.task import TwoArmLiftConfig  # heavy: the lift's package imports MuJoCo

        have = getattr(env, "unwrapped", env).config
        want = TwoArmLiftConfig(**{"backend": have.backend, **cfg.env_kwargs})
        # shared_features compared as the names it resolves to (True, a list and a string can say the same)
        names = [f.name for f in dataclasses.fields(TwoArmLiftConfig) if f.name not in _NOT_THE_TASK | {"shared_features"}]
        differ = [f"{name}={getattr(have, name)!r} (the preset: {getattr(want, name)!r})"
                  for name in ["shared_feature_names", *names] if getattr(have, name) != getattr(want, name)]
    else:
        want_env = make_parallel_env(env_name, "mujoco", cfg.env_kwargs)
        try:
            differ = [f"{what} space of {agent}" for agent in want_env.possible_agents
                      for what in ("observation", "action")
                      if getattr(env, f"{what}_space")(agent) != getattr(want_env, f"{what}_space")(agent)]
        finally:
            want_env.close()
    if differ:
        settings = ", ".join(f"{k}={v!r}" for k, v in cfg.env_kwargs.items())
        raise ConfigError(
            f"the env's settings are not the {cfg.algo} preset's: {'; '.join(differ)}. Build it with the preset's "
            f"settings ({settings}), pass the env's name (preset_team({env_name!r}, {cfg.algo!r})), or use make_team "
            "with your own constructor arguments"
        )


def preset_agent_kwargs(cfg: ResolvedConfig, env: Any, given: Mapping[str, Any] | None = None) -> dict[str, dict[str, Any]]:
    """Per-agent constructor arguments of the preset: each agent's own exploration noise (unless ``given`` sets
    ``action_noise``), from the preset's ``noise_type`` / ``noise_std`` and that agent's action size."""
    if "action_noise" in (given or {}):
        return {}
    return {agent: {"action_noise": cfg.make_action_noise(int(env.action_space(agent).shape[0]))}
            for agent in env.possible_agents}


def scene_and_start(env: Any) -> tuple[Any, dict[str, Any]]:
    """The lift's MuJoCo model and each arm's joint angles at a reset: what the scripted lift is built on."""
    obs, _ = env.reset()
    return env.model, {agent: obs[agent][:6] for agent in env.possible_agents}


def attach_scripted_warmup(models: Mapping[Any, Any], scene: Any, start: Mapping[str, Any]) -> None:
    """``warmup_policy: scripted``: each model warms up with the scripted lift on its own observation."""
    # heavy: the scripted lift builds IK helpers on the MuJoCo model, needed by this option only
    from sb3_aen.envs.two_arm_lift.scripted import scripted_warmup_policy

    for agent, model in models.items():
        model.warmup_policy = scripted_warmup_policy(scene, agent, start=start)


def preset_team(env: Any, preset: str = "aen_td3", seed: int | None = None, *, algo: Any = None,
                agent_kwargs: Mapping[str, Mapping[str, Any]] | None = None, policy: Any = None, demos: Any = None,
                **kwargs: Any) -> Any:
    """:func:`~sb3_aen.multiagent.make_team` with a shipped preset's whole recipe (see the module docstring)::

        team = preset_team("two_arm_lift", "aen_td3", seed=0)  # the env built with the preset's settings
        team.learn(50_000, progress_bar=True)                    # the budget of every holding result

    :param env: ``"two_arm_lift"`` / ``"cooperative"`` (built with the preset's env settings, the native MuJoCo
        backend), or a built PettingZoo env of sb3-aen's that has them (refused, naming the difference, otherwise).
    :param preset: a team preset: ``"aen_td3"`` (default), ``"itd3"``, ``"aen_sac"``, ``"aen_tqc"``, ``"aen_crossq"``.
    :param seed: as for ``make_team`` (agent k's model gets ``seed + k``).
    :param algo: optional; must be the preset's algorithm if given.
    :param agent_kwargs: per-agent overrides, as for ``make_team``.
    :param demos: recorded episodes (a folder written by ``sb3-aen record``, a Minari id, or
        :class:`~sb3_aen.multiagent.demonstrations.Demonstrations`) that pre-fill every replay buffer, *instead of*
        the preset's scripted warm-up (``sb3-aen train --demos``); the warm-up steps then draw from
        ``warmup_action_std`` around zero. Refused, naming the difference, if they were recorded on other spaces.
    :param kwargs: override the preset's constructor arguments (``learning_starts=500``, ``tensorboard_log=...``).
    :return: the team's :class:`~sb3_aen.multiagent.Coordinator` (its env: ``team.env``).
    """
    spec = registry.get(preset)
    if algo is not None and algo != spec.team_name and getattr(algo, "__name__", None) != spec.team_name:
        raise ConfigError(f"algo={algo!r} contradicts preset={preset!r} (a {spec.team_name} team); give one of them")
    if isinstance(env, str):
        env_name = env
        cfg = preset_config(preset, env_name)
        env = make_parallel_env(env_name, "mujoco", cfg.env_kwargs)
    else:
        env_name = env_name_of(env)
        cfg = preset_config(preset, env_name)
        check_env_settings(env, env_name, cfg)
    noise = preset_agent_kwargs(cfg, env, kwargs)
    per_agent = {agent: {**noise.get(agent, {}), **dict((agent_kwargs or {}).get(agent, {}))} for agent in env.possible_agents}
    # make_team's own default policy is the presets' too: a policy other than it is the caller's choice
    policy = cfg.policy if policy in (None, "MlpPolicy") else policy
    assert spec.team_name is not None  # a team's preset: preset_config refused any other
    team = make_team(env, spec.team_name, policy=policy, seed=seed, agent_kwargs=per_agent, **{**cfg.model_kwargs, **kwargs})
    if demos is not None:
        team.add_demonstrations(demos)
    elif cfg.warmup_policy:
        if env_name != "two_arm_lift":
            raise ConfigError(f"warmup_policy={cfg.warmup_policy!r} exists for the two_arm_lift env only, not {env_name!r}")
        attach_scripted_warmup(team.models, *scene_and_start(env))
    return team
