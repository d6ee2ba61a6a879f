"""Put our algorithms, samplers and converters into rl-zoo3's tables (the plugin pattern rl-zoo3 documents).

rl-zoo3 keeps ``ALGOS`` (``rl_zoo3.utils``), ``HYPERPARAMS_SAMPLER`` and ``HYPERPARAMS_CONVERTER``
(``rl_zoo3.hyperparams_opt``) as plain dicts that ``train``, ``enjoy`` and the ``ExperimentManager`` read at
call time; :func:`register` adds to them in place and then imports our gymnasium ids.
"""

from __future__ import annotations

from typing import Any

from sb3_aen import registry
from sb3_aen.zoo.hyperparams_opt import convert_aen_td3_params, sample_aen_td3_params


def zoo_algorithms() -> dict[str, Any]:
    """``{rl-zoo3 name: class}`` of what we register: every entry of :mod:`sb3_aen.registry` (a team algorithm
    as its facade, one learner per agent behind one model's face; ``td3`` as our TD3, SB3's TD3 plus
    ``warmup_action_std`` / ``actor_init_scale``)."""
    return {spec.name: spec.load_zoo() for spec in registry.REGISTRY}


ZOO_ALGOS = tuple(spec.name for spec in registry.REGISTRY)


def register() -> None:
    """Register the algorithms of :mod:`sb3_aen.registry` (``aen_td3``, ``itd3``, ``aen_sac``, ``td3``: our TD3)
    into rl-zoo3, and our gymnasium ids. Idempotent."""
    from rl_zoo3 import hyperparams_opt, utils

    utils.ALGOS.update(zoo_algorithms())
    for name in ZOO_ALGOS:
        hyperparams_opt.HYPERPARAMS_SAMPLER[name] = sample_aen_td3_params
        hyperparams_opt.HYPERPARAMS_CONVERTER[name] = convert_aen_td3_params
    import sb3_aen.envs
    import sb3_aen.zoo.envs  # noqa: F401  (sb3_aen/CooperativeLift-v0)
