"""The object rl-zoo3 trains when ``--algo aen_td3`` (or ``itd3``): a team that looks like one SB3 model.

rl-zoo3 builds every model as ``ALGOS[algo](env=vec_env, **hyperparams)`` on the *centralized* gymnasium
env (joint observation, joint action) and then calls ``learn``, ``predict``, ``save`` and, in its callbacks
(``EvalCallback``, ``CheckpointCallback``, the Optuna ``TrialEvalCallback``), ``get_env``, ``logger``,
``num_timesteps``, ``get_vec_normalize_env``, ``save_replay_buffer``. :class:`AENTeam` offers exactly that
face while the work is done by a :class:`~sb3_aen.multiagent.Coordinator` of one AENTD3 learner per agent:

- the multi-agent structure (agents, their spaces, shared features) is read from the PettingZoo
  ``ParallelEnv`` behind the gymnasium env (``env.unwrapped.parallel`` or ``env.unwrapped.env``);
- the team steps the gymnasium env rl-zoo3 built (so its ``Monitor`` log and wrappers still see every step)
  through a PettingZoo face that splits the joint observation into the agents' parts (these env and noise
  adapters are :mod:`sb3_aen.zoo.adapters`; their names are importable from here too);
- ``predict(joint_obs)`` gives each agent only its own view and concatenates their actions;
- ``save(path)`` writes one zip (the team checkpoint inside) and, next to it, ``<name>_team/`` with the
  per-agent SB3 zips and ``manifest.json`` (``Coordinator.load`` / ``AENTD3.load`` read those directly).

The centralized env must have one copy (``n_envs: 1``, ``--vec-env dummy``): the team steps one joint env.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
import time
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback, ProgressBarCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl
from stable_baselines3.common.vec_env import VecEnv

from sb3_aen.common.files import atomic_path
from sb3_aen.common.imports import import_object
from sb3_aen.multiagent import Coordinator, make_team
from sb3_aen.version import __version__
from sb3_aen.zoo.adapters import (
    JointEnvAsParallel,
    SpacesOnlyParallelEnv,
    find_parallel_env,
    single_gym_env,
    split_action_noise,
)
from sb3_aen.zoo.structure import TeamStructure

TEAM_ZIP_FORMAT = "sb3_aen.zoo_team"
TEAM_ZIP_VERSION = 1
TEAM_ZIP_META = "sb3_aen_team.json"
TEAM_ZIP_FOLDER = "team"


# -- rl-zoo3's callbacks see the facade as their model ----------------------------------------------------------
class _FacadeCallback(BaseCallback):
    """Team-level callback the coordinator runs; it presents ``facade`` (not the coordinator) to SB3 callbacks."""

    def __init__(self, inner: BaseCallback, facade: AENTeam) -> None:
        super().__init__()
        self.inner = inner
        self.facade = facade

    def init_callback(self, model: Any) -> None:  # model: the coordinator
        self.model = model
        self.inner.init_callback(self.facade)  # type: ignore[arg-type]

    def on_training_start(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        self.inner.on_training_start({**locals_, "self": self.facade}, globals_)

    def on_rollout_start(self) -> None:
        self.inner.on_rollout_start()

    def on_step(self) -> bool:
        self.n_calls += 1
        self.num_timesteps = self.facade.num_timesteps
        return self.inner.on_step()

    def _on_step(self) -> bool:
        return True

    def update_locals(self, locals_: dict[str, Any]) -> None:
        # The SB3 names single-learner callbacks read (dones, rewards, infos), from the joint step.
        agents = self.facade.structure.agents
        infos = locals_.get("infos") or {}
        rewards = locals_.get("rewards") or {}
        extra = {
            "self": self.facade,
            "dones": np.array([bool(locals_.get("done", False))]),
            "rewards": np.array([np.mean([rewards[a] for a in agents if a in rewards]) if rewards else 0.0], dtype=np.float32),
            "infos": [dict(infos.get(agents[0], {}))],
        }
        if locals_.get("joint_actions"):
            extra["actions"] = self.facade.structure.join_actions(locals_["joint_actions"])[None]
        self.inner.update_locals({**locals_, **extra})

    def on_rollout_end(self) -> None:
        self.inner.on_rollout_end()

    def on_training_end(self) -> None:
        self.inner.on_training_end()


class _PrefixedLogger(Logger):
    """An agent's face of a logger shared by the team: its keys get the agent's name as prefix."""

    def __init__(self, inner: Logger, prefix: str) -> None:
        super().__init__(folder=inner.get_dir(), output_formats=[])
        self.inner = inner
        self.prefix = prefix

    def record(self, key: str, value: Any, exclude: str | tuple[str, ...] | None = None) -> None:
        self.inner.record(f"{self.prefix}/{key}", value, exclude)

    def record_mean(self, key: str, value: Any, exclude: str | tuple[str, ...] | None = None) -> None:
        self.inner.record_mean(f"{self.prefix}/{key}", value, exclude)

    def dump(self, step: int = 0) -> None:
        self.inner.dump(step)


def _zip_path(path: str | os.PathLike | io.BufferedIOBase) -> Path:
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"a team saves to a file path, got {type(path).__name__}")
    path = Path(path)
    return path.with_suffix(".zip") if path.suffix == "" else path


def team_folder_of(zip_path: str | os.PathLike) -> Path:
    """The ``<name>_team/`` folder :meth:`AENTeam.save` writes next to ``<name>.zip`` (per-agent zips + manifest)."""
    p = _zip_path(zip_path)
    return p.with_name(f"{p.stem}_team")


# -- the facade ------------------------------------------------------------------------------------------------
class AENTeam:
    """A team of AENTD3 learners (one per agent) behind the constructor and methods of one SB3 model.

    ``AENTeam("MlpPolicy", env, **aen_td3_kwargs)``: ``env`` is the centralized view of a multi-agent task
    (an id such as ``"sb3_aen/CooperativeLift-v0"``, a gymnasium env, or the single-env ``DummyVecEnv`` rl-zoo3
    builds); every keyword argument of :class:`~sb3_aen.AENTD3` (``learning_rate``, ``batch_size``,
    ``learning_starts``, ``warmup_action_std``, ``policy_kwargs``...) goes to every agent's learner.
    ``action_noise`` over the joint action is split into the agents' slices.

    :param policy: each learner's policy (``"MlpPolicy"``).
    :param env: the centralized env (see above).
    :param seed: agent k's learner gets ``seed + k``; the joint env's first reset gets ``seed``.
    :param include_shared: append the task's shared features to each agent's view (as the centralized
        observation does).
    :param agent_kwargs: per-agent overrides ``{agent: {...}}``.
    :param kwargs: constructor arguments of every learner.
    """

    #: the algorithm of every learner (a name :func:`~sb3_aen.multiagent.make_team` knows)
    algorithm: ClassVar[str] = "AENTD3"

    def __init__(
        self,
        policy: str | type = "MlpPolicy",
        env: Any = None,
        seed: int | None = None,
        verbose: int = 0,
        include_shared: bool = True,
        agent_kwargs: Mapping[str, Mapping[str, Any]] | None = None,
        action_noise: Any = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        if env is None:
            raise ValueError(f"{type(self).__name__} needs the env to know the team's agents (env=None given)")
        self.policy_name: str | type | None = policy
        self.verbose = verbose
        self.include_shared = include_shared
        self._attach_env(env)
        noises = split_action_noise(action_noise, self.structure)
        per_agent = {a: {"action_noise": noises[a], **dict((agent_kwargs or {}).get(a, {}))} for a in self.structure.agents}
        unknown = [a for a in (agent_kwargs or {}) if a not in per_agent]
        if unknown:
            raise ValueError(
                f"agent_kwargs names unknown agents {unknown}; the team's agents are {list(self.structure.agents)}"
            )
        self.coordinator: Coordinator = make_team(
            self._parallel,
            self.algorithm,
            policy=policy,
            seed=seed,
            include_shared=include_shared,
            agent_kwargs=per_agent,
            verbose=verbose,
            **kwargs,
        )
        self.seed = seed

    # -- env ----------------------------------------------------------------------------------------------
    def _attach_env(self, env: Any, expected: TeamStructure | None = None) -> None:
        gym_env, vec_env = single_gym_env(env)
        structure = TeamStructure.from_parallel_env(find_parallel_env(gym_env))
        if expected is not None and not structure.same_as(expected):
            raise ValueError(
                f"the env's agents/spaces {structure.to_dict()} differ from the team's {expected.to_dict()}"
            )
        self.structure = structure
        self.env: VecEnv | None = vec_env
        self._parallel: Any = JointEnvAsParallel(gym_env, structure)
        self.observation_space = structure.joint_observation_space()
        self.action_space = structure.joint_action_space()

    def get_env(self) -> VecEnv | None:
        """The centralized ``VecEnv`` (what rl-zoo3 passed), as SB3's ``model.get_env()``."""
        return self.env

    def set_env(self, env: Any, force_reset: bool = True) -> None:
        """Attach a centralized env with the same agents and spaces (e.g. after :meth:`load` without one)."""
        self._attach_env(env, expected=self.structure)
        old = self.coordinator
        self.coordinator = Coordinator(
            self._parallel, old.models, seed=old.seed, include_shared=old.include_shared, verbose=old.verbose
        )
        # The new env starts a fresh episode, unseeded (as after Coordinator.load); counters carry over.
        self.coordinator._seed_pending = False
        self.coordinator.num_timesteps = old.num_timesteps
        self.coordinator._episode_num = getattr(old, "_episode_num", 0)

    def get_vec_normalize_env(self) -> None:
        return None

    # -- the SB3 attributes callbacks read ---------------------------------------------------------------------
    @property
    def models(self) -> dict[str, Any]:
        """The per-agent SB3 models (``{agent: AENTD3}``)."""
        return self.coordinator.models

    @property
    def num_timesteps(self) -> int:
        """Joint env steps taken (each agent's ``num_timesteps`` advances by as many)."""
        return self.coordinator.num_timesteps

    @num_timesteps.setter
    def num_timesteps(self, value: int) -> None:
        self.coordinator.num_timesteps = int(value)

    @property
    def logger(self) -> Logger:
        """The team logger: a record goes to every agent's logger (and TensorBoard run)."""
        return self.coordinator.logger

    def set_logger(self, logger: Logger) -> None:
        """Log every agent to ``logger``, each key prefixed with the agent's name (``left/train/actor_loss``)."""
        for agent, model in self.models.items():
            model.set_logger(_PrefixedLogger(logger, agent))

    @property
    def n_envs(self) -> int:
        return 1

    @property
    def device(self) -> Any:
        return next(iter(self.models.values())).device

    @property
    def replay_buffer(self) -> dict[str, Any]:
        return {a: m.replay_buffer for a, m in self.models.items()}

    def dump_logs(self) -> None:
        for model in self.models.values():
            model.dump_logs()

    def set_random_seed(self, seed: int | None = None) -> None:
        """Agent k's learner gets ``seed + k``."""
        for k, model in enumerate(self.models.values()):
            model.set_random_seed(None if seed is None else seed + k)

    # -- training and inference ------------------------------------------------------------------------------
    def learn(
        self,
        total_timesteps: int,
        callback: Any = None,
        log_interval: int | None = 4,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> AENTeam:
        """Train the team for ``total_timesteps`` joint steps; SB3 callbacks see this object as their model.

        Each agent logs to TensorBoard as ``<tb_log_name>_<agent>`` (default ``tb_log_name``: the algorithm).
        """
        if isinstance(self._parallel, SpacesOnlyParallelEnv):
            raise RuntimeError(f"{type(self).__name__} was loaded without an env; call set_env(env) before learn()")
        if isinstance(callback, list):
            callback = CallbackList([c if isinstance(c, BaseCallback) else ConvertCallback(c) for c in callback])
        elif callback is None:
            callback = CallbackList([])
        elif not isinstance(callback, BaseCallback):
            callback = ConvertCallback(callback)
        if progress_bar:
            callback = CallbackList([callback, ProgressBarCallback()])
        self.coordinator.learn(
            total_timesteps,
            callback=_FacadeCallback(callback, self),
            log_interval=log_interval,  # type: ignore[arg-type]
            tb_log_name=tb_log_name or self.algorithm,
            reset_num_timesteps=reset_num_timesteps,
        )
        return self

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]:
        """Joint action for a centralized observation (one, or a batch): each agent acts on its own view only."""
        parts, shared = self.structure.split_observation(observation)
        actions = self.coordinator.predict(parts, deterministic=deterministic, shared_obs=shared)
        return self.structure.join_actions(actions), state

    # -- persistence --------------------------------------------------------------------------------------
    def _metadata(self) -> dict[str, Any]:
        return {
            "format": TEAM_ZIP_FORMAT,
            "format_version": TEAM_ZIP_VERSION,
            "facade": f"{type(self).__module__}:{type(self).__qualname__}",
            "algorithm": self.algorithm,
            "structure": self.structure.to_dict(),
            "include_shared": self.include_shared,
            "num_timesteps": int(self.num_timesteps),
            "sb3_aen_version": __version__,
            "saved_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }

    def save(self, path: str | os.PathLike, exclude: Any = None, include: Any = None, team_folder: bool = True) -> Path:
        """Write the team as one zip (``<path>.zip`` if ``path`` has no suffix) and its ``<name>_team/`` folder.

        The zip holds ``sb3_aen_team.json`` (agents, spaces, algorithm) and ``team/`` (the
        :meth:`Coordinator.save` checkpoint: ``manifest.json`` and one SB3 zip per agent). It is written to a
        temporary file and renamed, so it is never half-written. ``exclude`` / ``include`` are accepted for
        SB3 compatibility and ignored.

        :param team_folder: also write the checkpoint unzipped as ``<name>_team/`` next to the zip.
        :return: the zip's path.
        """
        target = _zip_path(path)
        target.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=f".{target.stem}.", dir=target.parent) as tmp:
            folder = team_folder_of(target) if team_folder else Path(tmp) / TEAM_ZIP_FOLDER
            self.coordinator.save(folder)
            with atomic_path(target) as part, zipfile.ZipFile(part, "w", compression=zipfile.ZIP_DEFLATED) as zf:
                zf.writestr(TEAM_ZIP_META, json.dumps(self._metadata(), indent=2))
                for file in sorted(folder.rglob("*")):
                    if file.is_file():
                        zf.write(file, f"{TEAM_ZIP_FOLDER}/{file.relative_to(folder).as_posix()}")
        return target

    @staticmethod
    def read_metadata(path: str | os.PathLike) -> dict[str, Any]:
        """The ``sb3_aen_team.json`` of a team zip; ``ValueError`` if ``path`` is not one."""
        target = _zip_path(path)
        if not target.is_file():
            raise FileNotFoundError(f"no team zip at {target}")
        with zipfile.ZipFile(target) as zf:
            if TEAM_ZIP_META not in zf.namelist():
                raise ValueError(
                    f"{target} is not an sb3_aen team zip (no {TEAM_ZIP_META}); a single agent's zip loads with AENTD3.load"
                )
            meta = json.loads(zf.read(TEAM_ZIP_META))
        if meta.get("format") != TEAM_ZIP_FORMAT or meta.get("format_version", 0) > TEAM_ZIP_VERSION:
            raise ValueError(f"{target}: unsupported team zip format {meta.get('format')!r} v{meta.get('format_version')}")
        return meta

    @classmethod
    def load(
        cls,
        path: str | os.PathLike,
        env: Any = None,
        device: str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> AENTeam:
        """Restore a team saved by :meth:`save`.

        :param path: the team zip.
        :param env: the centralized env to continue training on (``None``: the team can ``predict``; call
            :meth:`set_env` before ``learn``).
        :param device: torch device of the learners.
        :param custom_objects: passed to every learner's ``load``.
        :param kwargs: attributes to change on every learner (rl-zoo3 passes ``seed``, ``buffer_size``,
            ``learning_rate``...); ``seed`` gives agent k ``seed + k``; a joint ``action_noise`` is split per agent.
        """
        meta = cls.read_metadata(path)
        structure = TeamStructure.from_dict(meta["structure"])
        seed = kwargs.pop("seed", None)
        noises = split_action_noise(kwargs.pop("action_noise", None), structure) if "action_noise" in kwargs else None
        kwargs.pop("policy", None)  # the policy class is in each learner's zip
        self = cls.__new__(cls)
        self.policy_name = None
        self.verbose = int(kwargs.get("verbose", 0))
        self.include_shared = bool(meta.get("include_shared", True))
        if env is not None:
            self._attach_env(env, expected=structure)
        else:
            self.structure = structure
            self.env = None
            self._parallel = SpacesOnlyParallelEnv(structure)
            self.observation_space = structure.joint_observation_space()
            self.action_space = structure.joint_action_space()
        with tempfile.TemporaryDirectory(prefix="sb3_aen_team_") as tmp, zipfile.ZipFile(_zip_path(path)) as zf:
            for name in zf.namelist():
                if name.startswith(f"{TEAM_ZIP_FOLDER}/") and ".." not in Path(name).parts:
                    zf.extract(name, tmp)
            folder = Path(tmp) / TEAM_ZIP_FOLDER
            manifest = Coordinator.read_manifest(folder)
            models = {}
            for k, agent in enumerate(manifest["agents"]):
                kw = dict(kwargs)
                if seed is not None:
                    kw["seed"] = seed + k
                if noises is not None:
                    kw["action_noise"] = noises[agent]
                algo = import_object(manifest["algorithms"][agent])
                models[agent] = algo.load(
                    folder / manifest["files"][agent]["model"], env=None, device=device, custom_objects=custom_objects, **kw
                )
        self.coordinator = Coordinator(
            self._parallel, models, seed=seed, include_shared=self.include_shared, verbose=self.verbose
        )
        self.coordinator._seed_pending = seed is not None and env is not None
        self.coordinator.num_timesteps = int(meta.get("num_timesteps", manifest.get("num_timesteps", 0)))
        self.seed = seed
        return self

    def save_replay_buffer(self, path: str | Path | io.BufferedIOBase) -> None:
        """Save every agent's replay buffer into one pickle (``{agent: buffer}``)."""
        save_to_pkl(path, self.replay_buffer, self.verbose)

    def load_replay_buffer(self, path: str | Path | io.BufferedIOBase, truncate_last_traj: bool = True) -> None:
        """Load the buffers written by :meth:`save_replay_buffer` (``truncate_last_traj`` applies to HER only)."""
        buffers = load_from_pkl(path, self.verbose)
        if not isinstance(buffers, Mapping) or sorted(buffers) != sorted(self.models):
            raise ValueError(f"{path} does not hold one replay buffer per agent {list(self.models)}")
        for agent, model in self.models.items():
            model.replay_buffer = buffers[agent]
            model.replay_buffer.device = model.device


class ITD3Team(AENTeam):
    """The paper's independent-TD3 ablation as a team: every learner is AENTD3 without the AEN (``independent=True``)."""

    algorithm: ClassVar[str] = "ITD3"


_FACADES: dict[str, type[AENTeam]] = {"AENTD3": AENTeam, "ITD3": ITD3Team}


def team_facade(algorithm: str) -> type[AENTeam]:
    """The facade class of a team algorithm (a name :func:`~sb3_aen.multiagent.make_team` knows): ``AENTeam``
    for AENTD3, ``ITD3Team``, and for any other (``"AENSAC"``) an :class:`AENTeam` subclass made once, so a
    registry entry needs no class here."""
    if algorithm not in _FACADES:
        _FACADES[algorithm] = type(
            f"{algorithm}Team",
            (AENTeam,),
            {"algorithm": algorithm, "__module__": __name__, "__doc__": f"A team of {algorithm} learners as one model."},
        )
    return _FACADES[algorithm]


__all__ = [
    "AENTeam",
    "ITD3Team",
    "JointEnvAsParallel",
    "SpacesOnlyParallelEnv",
    "find_parallel_env",
    "split_action_noise",
    "team_facade",
    "team_folder_of",
]
