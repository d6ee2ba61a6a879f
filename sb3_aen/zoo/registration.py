"""Add our algorithms, samplers and converters to rl-zoo3's tables (the plugin pattern rl-zoo3 documents).

rl-zoo3 keeps ``ALGOS`` (``rl_zoo3.utils``), ``HYPERPARAMS_SAMPLER`` and ``HYPERPARAMS_CONVERTER``
(``rl_zoo3.hyperparams_opt``) as plain dicts that ``train``, ``enjoy`` and the ``ExperimentManager`` read at
call time; :func:`register` adds to them in place (our gymnasium ids are registered on import).

It only adds: every rl-zoo3 entry keeps its object. Where one of our names is already rl-zoo3's, ours is
registered under another name (:data:`ZOO_NAMES`): sb3-aen's centralized TD3 baseline (``sb3_aen.TD3``, SB3's
TD3 plus ``warmup_action_std`` / ``actor_init_scale`` / ``actor_bc_weight``, tuned in our search space) is
``centralized_td3``, and ``--algo td3`` stays rl-zoo3's SB3 TD3 with rl-zoo3's sampler.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable, Mapping
from typing import Any

import sb3_aen.zoo.envs  # noqa: F401  (registers sb3_aen/CooperativeLift-v0; sb3_aen/TwoArmLift-v0 comes with sb3_aen)
from sb3_aen import registry
from sb3_aen.zoo.hyperparams_opt import convert_aen_td3_params, sample_aen_td3_params, without_keys
from sb3_aen.zoo.team_facade import team_facade

#: sb3-aen names (:mod:`sb3_aen.registry`, ``sb3-aen train --algo``) that are rl-zoo3's own names too -> the name
#: we register under instead (rl-zoo3's ``td3`` is SB3's TD3 with rl-zoo3's sampler; it stays so).
ZOO_NAMES: dict[str, str] = {"td3": "centralized_td3"}


def zoo_name(name: str) -> str:
    """The rl-zoo3 ``--algo`` of the sb3-aen algorithm ``name`` (``td3`` -> ``centralized_td3``, others unchanged)."""
    return ZOO_NAMES.get(name, name)


#: the rl-zoo3 names we add, in :mod:`sb3_aen.registry` order
ZOO_ALGOS: tuple[str, ...] = tuple(zoo_name(spec.name) for spec in registry.REGISTRY)


def spec_of(algo: str) -> registry.AlgorithmSpec | None:
    """The registry entry behind the rl-zoo3 ``--algo`` ``algo`` (``None`` for an rl-zoo3 algorithm of its own)."""
    for spec in registry.REGISTRY:
        if zoo_name(spec.name) == algo:
            return spec
    return None


def zoo_class(spec: registry.AlgorithmSpec) -> type:
    """The class rl-zoo3 trains for ``spec``: its ``zoo_cls``, else a generic team facade (team) or its class."""
    if spec.zoo_cls is not None:
        return registry.import_object(spec.zoo_cls)
    if spec.kind == registry.TEAM:
        return team_facade(spec.team_name or spec.name.upper())
    return spec.load()


def zoo_algorithms() -> dict[str, Any]:
    """``{rl-zoo3 name: class}`` of what we register: every entry of :mod:`sb3_aen.registry` (a team algorithm
    as its facade, one learner per agent behind one model's face; ``centralized_td3`` as our TD3)."""
    return {zoo_name(spec.name): zoo_class(spec) for spec in registry.REGISTRY}


def _check_free(table: Mapping[str, Any], entries: Mapping[str, Any], table_name: str) -> None:
    """``RuntimeError`` if a name of ``entries`` is in ``table`` with another object."""
    clashes = [name for name, obj in entries.items() if name in table and table[name] is not obj]
    if clashes:
        taken = ", ".join(f"{name} ({table[name]!r})" for name in clashes)
        raise RuntimeError(
            f"cannot register sb3-aen's algorithms into rl-zoo3: {table_name} already has {taken}; "
            "sb3-aen adds to rl-zoo3's tables and never replaces an entry"
        )


def _takes(cls: type, name: str) -> bool:
    """Whether ``cls(...)`` accepts the keyword ``name`` (following ``**kwargs`` up the classes it passes them to)."""
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        params = inspect.signature(init).parameters
        if name in params:
            return True
        if not any(p.kind == p.VAR_KEYWORD for p in params.values()):
            return False
    return False


def _not_taken() -> dict[str, tuple[str, ...]]:
    """``{rl-zoo3 name: hyperparameters of our search space its class does not take}``, where there are any."""
    out = {}
    for spec in registry.REGISTRY:
        try:
            cls = spec.load()
        except registry.MissingExtraError:  # its facade says what to install when it is trained
            continue
        missing = tuple(key for key in ("tau",) if not _takes(cls, key))
        if missing:
            out[zoo_name(spec.name)] = missing
    return out


@functools.cache  # register() is idempotent: the same wrapped objects every time
def _narrowed() -> dict[str, tuple[Callable[..., Any], Callable[..., Any]]]:
    return {
        name: (without_keys(sample_aen_td3_params, keys), without_keys(convert_aen_td3_params, keys))
        for name, keys in _not_taken().items()
    }


def register() -> None:
    """Add the algorithms of :mod:`sb3_aen.registry` (:data:`ZOO_ALGOS`: ``aen_td3``, ``itd3``, ``aen_sac``, ``aen_tqc``,
    ``aen_crossq``, ``centralized_td3``) to rl-zoo3's ``ALGOS``, with our sampler and converter,
    and register our gymnasium ids.

    Idempotent. Never replaces an rl-zoo3 entry: a name already there with another object (a newer rl-zoo3, or
    another plugin) raises ``RuntimeError`` before any table is changed.
    """
    from rl_zoo3 import hyperparams_opt, utils  # optional: rl-zoo3 (the zoo extra); AENTeam works without it

    algos = zoo_algorithms()
    sampler: dict[str, Callable[..., Any]] = dict.fromkeys(algos, sample_aen_td3_params)
    converter: dict[str, Callable[..., Any]] = dict.fromkeys(algos, convert_aen_td3_params)
    for name, (sample, convert) in _narrowed().items():  # one search space for all; an algorithm without tau gets none
        sampler[name], converter[name] = sample, convert
    tables: tuple[tuple[dict[str, Any], dict[str, Any], str], ...] = (
        (utils.ALGOS, algos, "ALGOS"),
        (hyperparams_opt.HYPERPARAMS_SAMPLER, sampler, "HYPERPARAMS_SAMPLER"),
        (hyperparams_opt.HYPERPARAMS_CONVERTER, converter, "HYPERPARAMS_CONVERTER"),
    )
    for table, entries, name in tables:  # all three checked before any is changed
        _check_free(table, entries, name)
    for table, entries, _ in tables:
        table.update(entries)
