"""Build a team: one SB3 model per agent, each on its own view, wired into a :class:`Coordinator`."""

from __future__ import annotations

import copy
import inspect
from collections.abc import Mapping
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_aen import registry
from sb3_aen.common.imports import import_object
from sb3_aen.multiagent.coordinator import Coordinator
from sb3_aen.multiagent.views import make_views

# Algorithm names a user may pass as a string; the value is "module:attribute" (imported lazily so that
# optional packages such as sb3_contrib are only needed when named). sb3-aen's own algorithms (AENTD3, ITD3,
# AENSAC, AENTQC, AENCrossQ) come from sb3_aen.registry, with the constructor arguments their name implies
# (the independent-TD3 ablation of the paper is AENTD3 without the AEN); names are matched case-insensitively.
_TEAM_SPECS: dict[str, registry.AlgorithmSpec] = {name.upper(): spec for name, spec in registry.team_algorithms().items()}
ALGORITHMS: dict[str, str] = {
    **{name: spec.cls for name, spec in _TEAM_SPECS.items() if not spec.kwargs},
    "TD3": "stable_baselines3:TD3",
    "SAC": "stable_baselines3:SAC",
    "DDPG": "stable_baselines3:DDPG",
    "TQC": "sb3_contrib:TQC",
    "CROSSQ": "sb3_contrib:CrossQ",
    "PPO": "stable_baselines3:PPO",
    "A2C": "stable_baselines3:A2C",
}
# pip extras of sb3-aen that bring an optional package
_EXTRA_OF_PACKAGE = {"sb3_contrib": "contrib"}


def resolve_algorithm(algo: str | type[BaseAlgorithm]) -> tuple[type[BaseAlgorithm], dict[str, Any]]:
    """Turn ``"AENTD3"``, ``"ITD3"``, ``"AENTQC"``, ``"TD3"``, ``"SAC"``, ``"TQC"``... or a class into (class, preset kwargs).

    :raises ImportError: the algorithm's package is not installed (the message names the pip extra that brings it).
    """
    if isinstance(algo, type):
        return algo, {}
    if not isinstance(algo, str):
        raise TypeError(f"algo must be an SB3 algorithm class or its name, got {algo!r}")
    key = algo.upper()
    if key in _TEAM_SPECS:  # registry.MissingExtraError names the extra when sb3_contrib is missing
        spec = _TEAM_SPECS[key]
        return spec.load(), dict(spec.kwargs)
    if key not in ALGORITHMS:
        known = sorted({*ALGORITHMS, *(spec.team_name or name for name, spec in _TEAM_SPECS.items())})
        raise ValueError(f"unknown algorithm {algo!r}; known: {known}, or pass a class")
    target = ALGORITHMS[key]
    module = target.partition(":")[0]
    try:
        cls = import_object(target)
    except ImportError as exc:
        extra = _EXTRA_OF_PACKAGE.get(module)
        how = f"pip install 'sb3-aen[{extra}]'" if extra else f"pip install {module.replace('_', '-')}"
        raise ImportError(f"algorithm {algo!r} needs the package {module!r}: {how}") from exc
    return cls, {}


def _accepts(cls: type, name: str) -> bool:
    return name in inspect.signature(cls.__init__).parameters  # type: ignore[misc]  # the class's own __init__


def make_team(
    env: Any,
    algo: str | type[BaseAlgorithm] = "AENTD3",
    policy: str | type = "MlpPolicy",
    seed: int | None = None,
    include_shared: bool = True,
    agent_kwargs: Mapping[str, Mapping[str, Any]] | None = None,
    **kwargs: Any,
) -> Coordinator:
    """One model of ``algo`` per agent of ``env``, on that agent's view, in a :class:`Coordinator`.

    An algorithm that takes ``observation_layout`` and ``partner_action_space`` (AENTD3) gets the view's
    derived layout and its partners' action space; any other SB3 off-policy algorithm is built like on a
    single-agent env::

        team = make_team(parallel_env(), "AENTD3", seed=0, learning_starts=200, policy_kwargs={"net_arch": [64, 64]})
        team.learn(5_000)

    The recipe the results were measured with (a preset's hyperparameters, per-agent noise, the scripted warm-up
    and the env's settings, exactly as ``sb3-aen train --algo aen_td3``) is :func:`sb3_aen.preset_team`::

        team = sb3_aen.preset_team("two_arm_lift", "aen_td3", seed=0)

    :param env: a PettingZoo ``ParallelEnv`` with flat Box spaces.
    :param algo: an SB3 off-policy algorithm class or name (``"AENTD3"``, ``"ITD3"``, ``"AENSAC"``, ``"AENTQC"``,
        ``"AENCrossQ"``, ``"TD3"``, ``"SAC"``, ...).
    :param policy: the policy passed to each model.
    :param seed: agent k's model gets ``seed + k`` (different exploration streams); the env's first
        reset gets ``seed``. ``None``: unseeded.
    :param include_shared: append the env's shared features to the views.
    :param agent_kwargs: per-agent overrides of ``kwargs``: ``{agent: {...}}``.
    :param kwargs: constructor arguments of every model (``learning_starts``, ``policy_kwargs``, ``tensorboard_log``,
        ``verbose``...); ``verbose`` also sets the coordinator's.
    :return: the team's coordinator; its ``models`` are the per-agent SB3 models.
    """
    cls, preset = resolve_algorithm(algo)
    views = make_views(env, include_shared=include_shared)
    agent_kwargs = dict(agent_kwargs or {})
    unknown = [a for a in agent_kwargs if a not in views]
    if unknown:
        raise ValueError(f"agent_kwargs names unknown agents {unknown}; the env's agents are {list(views)}")
    models = {}
    for k, (agent, view) in enumerate(views.items()):
        # Each model gets its own copy: SB3 writes into policy_kwargs, and stateful action noise (e.g.
        # Ornstein-Uhlenbeck) must not be shared between agents.
        kw = copy.deepcopy({**preset, **kwargs, **agent_kwargs.get(agent, {})})
        if seed is not None:
            kw.setdefault("seed", seed + k)
        if _accepts(cls, "observation_layout"):
            kw.setdefault("observation_layout", view.observation_layout)
        if _accepts(cls, "partner_action_space"):
            kw.setdefault("partner_action_space", view.partner_action_space)
        models[agent] = cls(policy, view, **kw)
    return Coordinator(env, models, seed=seed, include_shared=include_shared, verbose=int(kwargs.get("verbose", 0)))
