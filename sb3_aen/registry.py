"""The one table of sb3-aen's algorithms, read by the CLI, ``make_team``, the workflows, the zoo and export.

Adding an algorithm is one :class:`AlgorithmSpec` here plus its own files (its class, its preset
``sb3_aen/presets/<name>.yml``). Classes are named as
``"module:attribute"`` strings and imported on demand, so reading the table imports neither torch nor SB3.

Adding AEN-SAC was: the ``aen_sac`` line below, ``sb3_aen/aen_sac/`` (class and policy) and
``sb3_aen/presets/aen_sac.yml``. An algorithm built on an optional package names the pip extra that brings it
(``extra="contrib"`` for sb3-contrib's TQC and CrossQ): without it, :meth:`AlgorithmSpec.load` raises
:class:`MissingExtraError` saying what to install.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from sb3_aen.common.imports import import_object  # public here too: registry.import_object(spec.cls)

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

TEAM, SINGLE = "team", "single"
# The top-level packages each pip extra of sb3-aen brings (setup.cfg's extras_require).
EXTRA_PACKAGES: dict[str, tuple[str, ...]] = {"contrib": ("sb3_contrib",)}


class MissingExtraError(ImportError):
    """An algorithm needs an optional package that is not installed; the message names the pip extra."""


@dataclass(frozen=True)
class AlgorithmSpec:
    """One algorithm of sb3-aen.

    :param name: the name of the command line, the zoo and the preset (``aen_sac``).
    :param cls: ``"module:Class"`` of the SB3 algorithm each model is (``sb3_aen.aen_sac:AENSAC``).
    :param kind: ``"team"`` (one model per agent through :func:`~sb3_aen.multiagent.make_team`) or
        ``"single"`` (one model on the centralized joint view).
    :param preset: the hyperparameter file's name in ``sb3_aen/presets/`` (package data, :mod:`sb3_aen.presets`).
    :param label: how plots and tables name it.
    :param team_name: the name :func:`~sb3_aen.multiagent.make_team` knows it by (team algorithms).
    :param kwargs: constructor arguments the name implies (ITD3 is AENTD3 with ``independent=True``).
    :param zoo_cls: ``"module:Class"`` registered into rl-zoo3 (default: ``cls`` for a single algorithm,
        :func:`sb3_aen.zoo.team_facade.team_facade` of ``team_name`` for a team one; see
        :func:`sb3_aen.zoo.registration.zoo_class`: the zoo layer reads this table, never the other way round).
    :param extra: the pip extra of sb3-aen the class needs (a key of :data:`EXTRA_PACKAGES`), or None.
    """

    name: str
    cls: str
    kind: str
    preset: str
    label: str
    team_name: str | None = None
    kwargs: dict[str, Any] = field(default_factory=dict)
    zoo_cls: str | None = None
    extra: str | None = None

    def load(self) -> type[BaseAlgorithm]:
        """The algorithm class.

        :raises MissingExtraError: the package of the entry's ``extra`` is not installed (one line: what to install).
        """
        try:
            return import_object(self.cls)
        except ModuleNotFoundError as exc:
            raise self.missing_extra(exc) from None

    def missing_extra(self, exc: ModuleNotFoundError) -> ImportError:
        """The one-line :class:`MissingExtraError` for ``exc`` when it is this entry's extra missing, else ``exc``."""
        missing = (exc.name or "").split(".")[0]
        if self.extra is None or missing not in EXTRA_PACKAGES.get(self.extra, ()):
            return exc
        return MissingExtraError(
            f"{self.label} needs {missing}, which is not installed: pip install 'sb3-aen[{self.extra}]'", name=missing
        )

    def owns_module(self, module: str) -> bool:
        """Whether ``module`` is this entry's class module or inside its package (``sb3_aen.aen_tqc.aen_tqc``)."""
        own = self.cls.partition(":")[0]
        return module == own or module.startswith(own + ".")


REGISTRY: tuple[AlgorithmSpec, ...] = (
    AlgorithmSpec("aen_td3", "sb3_aen.aen_td3:AENTD3", TEAM, "aen_td3.yml", "AEN-TD3", team_name="AENTD3",
                  zoo_cls="sb3_aen.zoo.team_facade:AENTeam"),
    AlgorithmSpec("itd3", "sb3_aen.aen_td3:AENTD3", TEAM, "itd3.yml", "ITD3", team_name="ITD3",
                  kwargs={"independent": True}, zoo_cls="sb3_aen.zoo.team_facade:ITD3Team"),
    AlgorithmSpec("aen_sac", "sb3_aen.aen_sac:AENSAC", TEAM, "aen_sac.yml", "AEN-SAC", team_name="AENSAC"),
    # on sb3-contrib's TQC and CrossQ: the contrib extra
    AlgorithmSpec("aen_tqc", "sb3_aen.aen_tqc:AENTQC", TEAM, "aen_tqc.yml", "AEN-TQC", team_name="AENTQC",
                  extra="contrib"),
    AlgorithmSpec("aen_crossq", "sb3_aen.aen_crossq:AENCrossQ", TEAM, "aen_crossq.yml", "AEN-CrossQ",
                  team_name="AENCrossQ", extra="contrib"),
    # SB3's TD3 plus warmup_action_std / actor_init_scale (exactly SB3's TD3 without them): the centralized baseline
    AlgorithmSpec("td3", "sb3_aen.td3:TD3", SINGLE, "td3.yml", "TD3 (centralized)"),
)  # fmt: skip

ALGORITHMS: dict[str, AlgorithmSpec] = {spec.name: spec for spec in REGISTRY}


def load_class(path: str) -> Any:
    """The object a ``"module:Class"`` string names (a team manifest records its algorithms so), with the one-line
    :class:`MissingExtraError` of :meth:`AlgorithmSpec.load` where it is an algorithm whose extra is not installed:
    evaluate, video and plot of an AEN-TQC run without sb3-contrib used to end in a ModuleNotFoundError traceback."""
    try:
        return import_object(path)
    except ModuleNotFoundError as exc:
        module = path.partition(":")[0] if ":" in path else path.rpartition(".")[0]
        for spec in REGISTRY:
            if spec.owns_module(module):
                raise spec.missing_extra(exc) from None
        raise


def get(name: str) -> AlgorithmSpec:
    """The entry of ``name`` (``aen-sac`` and ``AEN_SAC`` work too); ``KeyError`` naming the known ones."""
    key = str(name).lower().replace("-", "_")
    if key not in ALGORITHMS:
        raise KeyError(f"unknown algorithm {name!r}; known: {', '.join(ALGORITHMS)}")
    return ALGORITHMS[key]


def team_algorithms() -> dict[str, AlgorithmSpec]:
    """``{make_team name: entry}`` of the team algorithms (``AENTD3``, ``ITD3``, ``AENSAC``, ``AENTQC``, ``AENCrossQ``)."""
    return {spec.team_name: spec for spec in REGISTRY if spec.kind == TEAM and spec.team_name}
