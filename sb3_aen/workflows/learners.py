"""The one learner interface the workflows drive: a team of models, or one centralized model.

``train``, ``finetune`` and ``resume`` (:mod:`sb3_aen.workflows.training`) never ask which kind of algorithm
they run; they ask the :class:`Learner`: build it (or load it from a run folder), learn for some steps with a
resumable checkpoint on Ctrl-C / SIGTERM, save it, close its env.

- :class:`TeamLearner`: one SB3 model per agent (AEN-TD3, ITD3, AEN-SAC: any ``kind="team"`` registry entry)
  stepped in lock-step by a :class:`~sb3_aen.multiagent.Coordinator` on the PettingZoo ``ParallelEnv``.
- :class:`SingleLearner`: one SB3 model (the registry's ``kind="single"`` entries: centralized TD3) on the
  joint gymnasium view in a VecEnv (``SubprocVecEnv`` for ``n_envs > 1``).

Which class an algorithm gets, and which SB3 class builds its models, come from :mod:`sb3_aen.registry`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from sb3_aen import registry
from sb3_aen.common.interrupts import StopOnRequest, StopRequest, TrainingInterrupted, interrupted
from sb3_aen.workflows.run_checkpoints import REPLAY_BUFFER, save_single_checkpoint
from sb3_aen.workflows.config import ConfigError, ResolvedConfig
from sb3_aen.workflows.demos import add_to_single_model, demonstrations_of
from sb3_aen.multiagent import Coordinator, make_team
from sb3_aen.multiagent.demonstrations import describe
from sb3_aen.workflows.run_envs import env_factory, make_parallel_env, make_single_env
from sb3_aen.workflows.evaluation import SpaceMismatchError, load_team
from sb3_aen.workflows.recipe import attach_scripted_warmup, preset_agent_kwargs, scene_and_start
from sb3_aen.workflows.runs import TEAM_DIR, RunInfo


class Learner:
    """What a run trains. Subclasses set :attr:`kind` and implement the env-specific parts.

    :param model: the trained object: a :class:`~sb3_aen.multiagent.Coordinator` or an SB3 model.
    :param train_env: the env it trains on (closed by :meth:`close`).
    """

    kind: ClassVar[str]

    def __init__(self, model: Any, train_env: Any) -> None:
        self.model = model
        self.train_env = train_env

    # -- what a kind provides ---------------------------------------------------------------------------------
    @classmethod
    def build(
        cls, cfg: ResolvedConfig, env: str, backend: str, seed: int | None, n_envs: int,
        tensorboard_log: str | None, verbose: int, kwargs: dict[str, Any],
    ) -> Learner:
        """A fresh learner of ``cfg.algo`` (``kwargs``: the model constructor's arguments)."""
        raise NotImplementedError

    @classmethod
    def train_env_of(cls, run: RunInfo, cfg: ResolvedConfig, n_envs: int | None = None) -> Any:
        """A fresh training env for continuing ``run`` with the settings ``cfg`` (``n_envs``: default the run's)."""
        raise NotImplementedError

    @classmethod
    def load(cls, run: RunInfo, train_env: Any, replay_buffer: bool) -> Learner:
        """The checkpoint of ``run`` on ``train_env`` (with its replay buffer if asked for and saved).

        The env is built first, by the caller, because building the lift draws from NumPy's global random
        state: the workflows keep the order (training env, evaluation env, checkpoint) a run has always used,
        so that the same seed gives the same result.
        """
        raise NotImplementedError

    @staticmethod
    def make_env(env: str, backend: str, env_kwargs: Mapping[str, Any]) -> Any:
        """An env of this kind's view (the evaluation env of a run)."""
        raise NotImplementedError

    @property
    def models(self) -> dict[Any, Any]:
        """``{agent: SB3 model}`` (a single learner: ``{None: model}``)."""
        raise NotImplementedError

    def save(self, folder: Path, replay_buffer: bool = False) -> Path:
        """Write the checkpoint into the run folder ``folder`` atomically; returns what was written."""
        raise NotImplementedError

    def learn(self, timesteps: int, callbacks: Sequence[BaseCallback], run_dir: Path, progress_bar: bool,
              reset: bool) -> None:
        """Train ``timesteps`` more steps. Ctrl-C / SIGTERM: stop at a step boundary, save a resumable checkpoint
        (with replay buffers) into ``run_dir`` and raise :class:`~sb3_aen.common.interrupts.TrainingInterrupted`."""
        raise NotImplementedError

    def _scene_and_start(self) -> tuple[Any, dict[str, Any]]:
        """Reset the training env: its MuJoCo model and ``{agent: start joint angles}`` (the scripted lift's reference)."""
        raise NotImplementedError

    # -- shared -----------------------------------------------------------------------------------------------
    @property
    def num_timesteps(self) -> int:
        return int(self.model.num_timesteps)

    def in_warmup(self) -> bool:
        """Some model has not reached ``learning_starts`` (a resumed run then re-attaches its warm-up policy)."""
        return any(m.num_timesteps < m.learning_starts for m in self.models.values())

    def attach_warmup_policy(self, cfg: ResolvedConfig, env: str) -> None:
        """``warmup_policy: scripted``: each model warms up with the scripted lift on its own observation."""
        if not cfg.warmup_policy:
            return
        if env != "two_arm_lift":
            raise ConfigError(f"warmup_policy={cfg.warmup_policy!r} exists for the two_arm_lift env only, not {env!r}")
        attach_scripted_warmup(self.models, *self._scene_and_start())

    def add_demonstrations(self, cfg: ResolvedConfig, env: str, backend: str) -> None:
        """``demos``: pre-fill every model's replay buffer with the recorded episodes (a fresh run only)."""
        demos = demonstrations_of(cfg)
        if demos is None:
            return
        try:
            n = self._add_demonstrations(demos, cfg, env, backend)
        except ValueError as exc:  # the dataset does not fit the env or the buffer
            raise ConfigError(f"demos={cfg.demos}: {exc}") from None
        print(f"demonstrations: {describe(demos)}; {n} rows pre-filled per replay buffer")

    def _add_demonstrations(self, demos: Any, cfg: ResolvedConfig, env: str, backend: str) -> int:
        """Pre-fill the models' buffers; the number of rows each got."""
        raise NotImplementedError

    def set_random_seed(self, seed: int | None) -> None:
        """Seed a loaded learner (``Coordinator.set_random_seed`` / SB3's ``set_random_seed``): a checkpoint holds no
        generator state, so without this a fine-tune or resume of the same checkpoint differs run to run."""
        self.model.set_random_seed(seed)

    def set_tensorboard(self, folder: Path) -> None:
        # set after building, so that a failed build never creates folders
        for m in self.models.values():
            m.tensorboard_log = str(folder)

    def close(self) -> None:
        self.train_env.close()

    @staticmethod
    def _with_warmup(learner: Learner, cfg: ResolvedConfig, env: str, backend: str) -> Learner:
        """``learner`` with its warm-up policy attached (its env closed if the option does not fit the env)."""
        try:
            learner.attach_warmup_policy(cfg, env)
            learner.add_demonstrations(cfg, env, backend)
        except ConfigError:
            learner.close()
            raise
        return learner

    @classmethod
    def _built(cls, model_fn: Callable[[], Any], train_env: Any, algo: str) -> Any:
        """``model_fn()``, turning a constructor's ``TypeError``/``ValueError`` into a ConfigError (env closed)."""
        try:
            return model_fn()
        except (TypeError, ValueError) as exc:
            train_env.close()
            raise ConfigError(f"cannot build the {algo} {'team' if cls.kind == registry.TEAM else 'model'}: {exc}") from None


class TeamLearner(Learner):
    """One model per agent through :func:`~sb3_aen.multiagent.make_team`, on one shared ``ParallelEnv``."""

    kind = registry.TEAM

    @classmethod
    def build(cls, cfg, env, backend, seed, n_envs, tensorboard_log, verbose, kwargs):
        if n_envs != 1:
            raise ConfigError(
                f"--n-envs {n_envs}: {cfg.algo} trains a team on one shared env (the Coordinator steps it in lock-step); "
                "only single-model algorithms (--algo td3) support several envs"
            )
        penv = make_parallel_env(env, backend, cfg.env_kwargs)
        noise = preset_agent_kwargs(cfg, penv, kwargs)  # the Python API's make_team(preset=...) calls the same
        team = cls._built(
            lambda: make_team(
                penv, registry.get(cfg.algo).team_name, policy=cfg.policy, seed=seed, agent_kwargs=noise,
                tensorboard_log=tensorboard_log, verbose=verbose, **kwargs,
            ),
            penv,
            cfg.algo,
        )
        return cls._with_warmup(cls(team, penv), cfg, env, backend)

    @classmethod
    def train_env_of(cls, run, cfg, n_envs=None):
        return make_parallel_env(run.env, run.backend, cfg.env_kwargs)

    @classmethod
    def load(cls, run, train_env, replay_buffer):
        penv = train_env
        team = load_team(run.model_path, penv)
        if replay_buffer:
            for agent, entry in Coordinator.read_manifest(run.model_path)["files"].items():
                if entry.get("replay_buffer"):
                    team.models[agent].load_replay_buffer(run.model_path / entry["replay_buffer"])
        return cls(team, penv)

    @staticmethod
    def make_env(env, backend, env_kwargs):
        return make_parallel_env(env, backend, env_kwargs)

    @property
    def models(self):
        return dict(self.model.models)

    def save(self, folder, replay_buffer=False):
        folder.mkdir(parents=True, exist_ok=True)
        return self.model.save(folder / TEAM_DIR, include_replay_buffers=replay_buffer)

    def learn(self, timesteps, callbacks, run_dir, progress_bar, reset):
        # The Coordinator stops at a joint-step boundary and writes the checkpoint itself (checkpoint_dir).
        self.model.learn(
            timesteps,
            callback=list(callbacks),
            progress_bar=progress_bar,
            tb_log_name="train",
            reset_num_timesteps=reset,
            checkpoint_dir=run_dir / TEAM_DIR,
        )

    def _scene_and_start(self):
        return scene_and_start(self.train_env)

    def _add_demonstrations(self, demos, cfg, env, backend):
        return self.model.add_demonstrations(demos)


class SingleLearner(Learner):
    """One SB3 model (the registry entry's class) on the centralized joint view, in a VecEnv."""

    kind = registry.SINGLE

    @classmethod
    def build(cls, cfg, env, backend, seed, n_envs, tensorboard_log, verbose, kwargs):
        if n_envs < 1:
            raise ConfigError(f"--n-envs must be >= 1, got {n_envs}")
        factory = env_factory(env, backend, cfg.env_kwargs)
        factory().close()  # build once here: bad env kwargs fail in this process with a clear message
        venv = cls._vec_env(factory, n_envs, seed)
        if "action_noise" not in kwargs:
            kwargs["action_noise"] = cfg.make_action_noise(int(venv.action_space.shape[0]))
        algo_cls = registry.get(cfg.algo).load()
        model = cls._built(
            lambda: algo_cls(cfg.policy, venv, seed=seed, tensorboard_log=tensorboard_log, verbose=verbose, **kwargs),
            venv,
            cfg.algo,
        )
        return cls._with_warmup(cls(model, venv), cfg, env, backend)

    @classmethod
    def train_env_of(cls, run, cfg, n_envs=None):
        n_envs = int(run.manifest.get("n_envs", 1)) if n_envs is None else n_envs
        return cls._vec_env(env_factory(run.env, run.backend, cfg.env_kwargs), n_envs, run.seed)

    @classmethod
    def load(cls, run, train_env, replay_buffer):
        venv = train_env
        try:
            model = registry.get(run.algo).load().load(run.model_path, env=venv, device="cpu")
        except ValueError as exc:
            venv.close()
            raise SpaceMismatchError(f"{run.model_path}: {str(exc).splitlines()[0]}") from None
        rb = run.path / REPLAY_BUFFER
        if replay_buffer and rb.is_file():
            model.load_replay_buffer(rb)
        return cls(model, venv)

    @staticmethod
    def _vec_env(factory: Any, n_envs: int, seed: int | None) -> Any:
        return make_vec_env(factory, n_envs=n_envs, seed=seed, vec_env_cls=SubprocVecEnv if n_envs > 1 else DummyVecEnv)

    @staticmethod
    def make_env(env, backend, env_kwargs):
        return make_single_env(env, backend, env_kwargs)

    @property
    def models(self):
        return {None: self.model}

    def save(self, folder, replay_buffer=False):
        folder.mkdir(parents=True, exist_ok=True)
        return save_single_checkpoint(self.model, folder, replay_buffer)

    def learn(self, timesteps, callbacks, run_dir, progress_bar, reset):
        # SB3's own learn handles no signal: the request is checked after every step by StopOnRequest.
        with StopRequest() as stop:
            self.model.learn(
                timesteps,
                callback=CallbackList([*callbacks, StopOnRequest(stop)]),
                progress_bar=progress_bar,
                tb_log_name="train",
                reset_num_timesteps=reset,
            )
            if stop.requested:
                raise interrupted(stop, lambda: self.save(run_dir, replay_buffer=True))

    def _add_demonstrations(self, demos, cfg, env, backend):
        if self.model.n_envs != 1:
            raise ConfigError(f"demos: a centralized model pre-fills one env's buffer; got --n-envs {self.model.n_envs}")
        return add_to_single_model(self.model, demos, env, backend, cfg.env_kwargs)

    def _scene_and_start(self):
        obs = self.train_env.reset()  # the centralized view starts [left 6, right 6, ...]
        return self.train_env.get_attr("model", indices=[0])[0], {"left": obs[0, :6], "right": obs[0, 6:12]}


LEARNERS: dict[str, type[Learner]] = {TeamLearner.kind: TeamLearner, SingleLearner.kind: SingleLearner}


def learner_class(algo: str) -> type[Learner]:
    """The learner of a registry algorithm (by its ``kind``)."""
    return LEARNERS[registry.get(algo).kind]


__all__ = ["LEARNERS", "Learner", "SingleLearner", "TeamLearner", "TrainingInterrupted", "learner_class"]
