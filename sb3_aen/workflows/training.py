"""Training workflows: one run (:func:`train_run`), the tightened-delta stage (:func:`finetune_run`), resuming an
interrupted run (:func:`resume_run`). ``sb3-aen train`` / ``finetune`` are thin wrappers of these.

``td3`` trains our :class:`sb3_aen.TD3` on the centralized gymnasium env ``sb3_aen/TwoArmLift-v0`` (in
``Monitor``, ``DummyVecEnv`` or ``SubprocVecEnv`` for ``n_envs > 1``); ``aen_td3`` / ``itd3`` train one model
per arm through :func:`~sb3_aen.multiagent.make_team` on ``parallel_env(...)``.
"""

from __future__ import annotations

import copy
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from sb3_aen.callbacks import DeltaScheduleCallback, PeriodicEvalCallback, TaskMetricsCallback
from sb3_aen.version import __version__
from sb3_aen.workflows.config import (
    ALGOS,
    ENVS,
    ConfigError,
    ResolvedConfig,
    apply_overrides,
    check_algo,
    check_backend,
    check_delta,
    check_env,
    load_hyperparams,
    parse_overrides,
    resolve_hyperparams,
)
from sb3_aen.workflows.envs import env_factory, make_parallel_env, make_single_env
from sb3_aen.workflows.evaluation import evaluate_policy, load_run_policy, summarize
from sb3_aen.workflows.io import atomic_write_json, atomic_write_yaml, read_json, to_plain
from sb3_aen.workflows.checkpoints import CHECKPOINT_JSON, REPLAY_BUFFER, prepare_resume, save_single_checkpoint
from sb3_aen.workflows.runs import (
    BEST_DIR,
    SNAPSHOTS_DIR,
    CONFIG_JSON,
    CONFIG_YAML,
    EPISODES_CSV,
    EVALUATIONS_CSV,
    EVALUATIONS_JSON,
    RUN_MANIFEST,
    TB_DIR,
    TEAM_DIR,
    RunError,
    RunInfo,
    commit_run_dir,
    new_manifest,
    prepare_run_dir,
    check_replaceable,
    read_run,
    write_manifest,
)



class TrainingStopped(KeyboardInterrupt):
    """Ctrl-C / SIGTERM stopped training; ``run_dir`` holds a resumable checkpoint (``sb3-aen train --resume``)."""

    def __init__(self, run_dir: Path, replaces: Path | None = None) -> None:
        text = f"training interrupted; resumable checkpoint in {run_dir} (continue: sb3-aen train --resume {run_dir})"
        if replaces is not None:
            text += f"; the run it is to replace, {replaces}, is untouched until the resumed run completes"
        super().__init__(text)
        self.run_dir = run_dir
        self.replaces = replaces


# -- building ---------------------------------------------------------------------------------------------------
def resolve_run_config(
    algo: str,
    env: str = "two_arm_lift",
    hyperparams: str | os.PathLike | Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | Iterable[str] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
) -> ResolvedConfig:
    """The hyperparameters of a run: the file (or a dict in rl-zoo3 form), then ``overrides``, then ``env_kwargs``."""
    algo, env = check_algo(algo), check_env(env)
    if overrides is not None and not isinstance(overrides, Mapping):
        overrides = parse_overrides(overrides)
    if isinstance(hyperparams, Mapping):
        raw = apply_overrides(hyperparams, overrides)
        cfg = resolve_hyperparams(algo, ENVS[env], raw, source=None)
    else:
        cfg = load_hyperparams(algo, env, hyperparams, overrides)
    if env_kwargs:
        raw = apply_overrides(cfg.hyperparams, {f"env_kwargs.{k}": v for k, v in env_kwargs.items()})
        cfg = resolve_hyperparams(algo, ENVS[env], raw, source=cfg.source)
    return cfg


def build_model(
    cfg: ResolvedConfig,
    env: str,
    backend: str,
    seed: int | None,
    n_envs: int = 1,
    tensorboard_log: str | None = None,
    verbose: int = 0,
    model_kwargs: Mapping[str, Any] | None = None,
    device: str = "cpu",
) -> tuple[Any, Any]:
    """``(model, train_env)``: an ``sb3_aen.TD3`` on a VecEnv, or a team :class:`~sb3_aen.Coordinator` on a
    ``ParallelEnv``. ``model_kwargs`` override the hyperparameter file's constructor arguments."""
    kwargs = {**cfg.model_kwargs, **dict(model_kwargs or {})}
    kwargs.setdefault("device", device)
    if ALGOS[cfg.algo]["kind"] == "team":
        return _build_team(cfg, env, backend, seed, n_envs, tensorboard_log, verbose, kwargs)
    return _build_single(cfg, env, backend, seed, n_envs, tensorboard_log, verbose, kwargs)


def _build_team(
    cfg: ResolvedConfig, env: str, backend: str, seed: int | None, n_envs: int,
    tensorboard_log: str | None, verbose: int, kwargs: dict[str, Any],
) -> tuple[Any, Any]:
    from sb3_aen.multiagent import make_team

    if n_envs != 1:
        raise ConfigError(
            f"--n-envs {n_envs}: {cfg.algo} trains a team on one shared env (the Coordinator steps it in lock-step); "
            "only --algo td3 supports several envs"
        )
    penv = make_parallel_env(env, backend, cfg.env_kwargs)
    noise = {}
    if "action_noise" not in kwargs:
        for agent in penv.possible_agents:
            n = int(penv.action_space(agent).shape[0])
            noise[agent] = {"action_noise": cfg.make_action_noise(n)}
    try:
        team = make_team(
            penv,
            ALGOS[cfg.algo]["team_algo"],
            policy=cfg.policy,
            seed=seed,
            agent_kwargs=noise,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            **kwargs,
        )
    except (TypeError, ValueError) as exc:
        penv.close()
        raise ConfigError(f"cannot build the {cfg.algo} team: {exc}") from None
    try:
        _attach_warmup_policy(cfg, env, team.models, lambda: _team_scene_and_start(penv))
    except ConfigError:
        penv.close()
        raise
    return team, penv


def _build_single(
    cfg: ResolvedConfig, env: str, backend: str, seed: int | None, n_envs: int,
    tensorboard_log: str | None, verbose: int, kwargs: dict[str, Any],
) -> tuple[Any, Any]:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from sb3_aen.td3 import TD3

    if n_envs < 1:
        raise ConfigError(f"--n-envs must be >= 1, got {n_envs}")
    factory = env_factory(env, backend, cfg.env_kwargs)
    factory().close()  # build once here: bad env kwargs fail in this process with a clear message
    vec_cls = SubprocVecEnv if n_envs > 1 else DummyVecEnv
    venv = make_vec_env(factory, n_envs=n_envs, seed=seed, vec_env_cls=vec_cls)
    if "action_noise" not in kwargs:
        kwargs["action_noise"] = cfg.make_action_noise(int(venv.action_space.shape[0]))
    try:
        model = TD3(cfg.policy, venv, seed=seed, tensorboard_log=tensorboard_log, verbose=verbose, **kwargs)
    except (TypeError, ValueError) as exc:
        venv.close()
        raise ConfigError(f"cannot build the td3 model: {exc}") from None
    try:
        _attach_warmup_policy(cfg, env, {None: model}, lambda: _single_scene_and_start(venv))
    except ConfigError:
        venv.close()
        raise
    return model, venv


def _team_scene_and_start(penv: Any) -> tuple[Any, dict[str, Any]]:
    obs, _ = penv.reset()
    return penv.model, {agent: obs[agent][:6] for agent in penv.possible_agents}


def _single_scene_and_start(venv: Any) -> tuple[Any, dict[str, Any]]:
    obs = venv.reset()  # the centralized view starts [left 6, right 6, ...]
    return venv.get_attr("model", indices=[0])[0], {"left": obs[0, :6], "right": obs[0, 6:12]}


def _attach_warmup_policy(cfg: ResolvedConfig, env: str, models: Mapping[Any, Any], scene_and_start: Any) -> None:
    """``warmup_policy: scripted``: each learner warms up with the scripted lift on its own observation
    (``{agent: model}`` for a team, ``{None: model}`` for the centralized learner). ``scene_and_start()``
    resets the env and gives its MuJoCo model and ``{agent: start joint angles}`` (the lift's reference)."""
    if not cfg.warmup_policy:
        return
    if env != "two_arm_lift":
        raise ConfigError(f"warmup_policy={cfg.warmup_policy!r} exists for the two_arm_lift env only, not {env!r}")
    from sb3_aen.envs.two_arm_lift.scripted import scripted_warmup_policy

    scene, start = scene_and_start()
    for agent, model in models.items():
        model.warmup_policy = scripted_warmup_policy(scene, agent, start=start)


def make_eval_fn(kind: str, eval_env: Any, episodes: int = 1, seed: int | None = 0) -> Any:
    """``model -> summary dict`` for :class:`~sb3_aen.callbacks.PeriodicEvalCallback` (noise-free)."""

    def evaluate(model: Any) -> dict[str, Any]:
        result = evaluate_policy(model, eval_env, kind, episodes, seed=seed)
        result.pop("episode_records", None)
        deltas = [getattr(getattr(eval_env, "unwrapped", eval_env), "delta", None)]
        result["delta"] = deltas[0] if isinstance(deltas[0], (int, float)) else None
        return result

    return evaluate


# what a run's manifest says about the whole run, not about its best checkpoint
_NOT_OF_BEST = ("wall_s", "finished_at", "first_success_timesteps", "final_evaluation", "best_evaluation")


def _callbacks(
    run_dir: Path,
    kind: str,
    eval_env: Any,
    eval_freq: int,
    eval_episodes: int,
    extra: Sequence[BaseCallback] = (),
    snapshot_freq: int = 0,
) -> tuple[list[BaseCallback], PeriodicEvalCallback]:
    def save_checkpoint_folder(model: Any, row: Any, folder: Path, **marks: Any) -> None:
        # a run folder of its own (config + manifest), so evaluate, export, share and finetune take it like any run
        save_model(model, kind, folder)
        for name in (CONFIG_JSON, CONFIG_YAML):
            shutil.copy2(run_dir / name, folder / name)
        manifest = {k: v for k, v in read_json(run_dir / RUN_MANIFEST).items() if k not in _NOT_OF_BEST}
        manifest.update(num_timesteps=int(row["timesteps"]), status="complete", final_evaluation=row, **marks)
        write_manifest(folder, manifest)

    def save_best(model: Any, row: Any) -> None:
        # The checkpoint of the best noise-free evaluation (SB3 EvalCallback's best_model): the lift's policies
        # can lose a lift later in training, so the end-of-training model is not always the one to ship.
        save_checkpoint_folder(model, row, run_dir / BEST_DIR, best_of_run=True)

    def save_snapshot(model: Any, row: Any) -> None:
        # checkpoints along the way (RUN/snapshots/<steps>/), for "the smallest budget at which it holds"
        steps = int(row["timesteps"])
        if snapshot_freq and steps % snapshot_freq == 0:
            save_checkpoint_folder(model, row, run_dir / SNAPSHOTS_DIR / str(steps), snapshot_of_run=True)

    evaluator = PeriodicEvalCallback(
        make_eval_fn(kind, eval_env, eval_episodes),
        eval_freq=eval_freq,
        csv_path=run_dir / EVALUATIONS_CSV,
        json_path=run_dir / EVALUATIONS_JSON,
        at_start=False,
        at_end=True,
        on_best=save_best,
        on_evaluation=save_snapshot if snapshot_freq else None,
    )
    cbs: list[BaseCallback] = [*extra, TaskMetricsCallback(run_dir / EPISODES_CSV), evaluator]
    return cbs, evaluator


def _learn(
    model: Any, kind: str, timesteps: int, callbacks: list[BaseCallback], run_dir: Path, progress_bar: bool, reset: bool
) -> None:
    """``learn`` with a resumable checkpoint on Ctrl-C / SIGTERM (raises :class:`TrainingStopped`)."""
    if kind == "team":
        from sb3_aen.multiagent import TrainingInterrupted

        try:
            model.learn(
                timesteps,
                callback=callbacks,
                progress_bar=progress_bar,
                tb_log_name="train",
                reset_num_timesteps=reset,
                checkpoint_dir=run_dir / TEAM_DIR,
            )
        except TrainingInterrupted:
            raise TrainingStopped(run_dir) from None
        return
    # SB3's own learn handles neither signal; SIGTERM (what a job scheduler or `kill` sends) is turned into the
    # same KeyboardInterrupt as Ctrl-C, so that both leave a resumable checkpoint.
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    try:
        model.learn(timesteps, callback=callbacks, progress_bar=progress_bar, tb_log_name="train", reset_num_timesteps=reset)
    except KeyboardInterrupt:
        if previous is not None:
            signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second SIGTERM must not cut the save short
        save_model(model, kind, run_dir, replay_buffer=True)
        raise TrainingStopped(run_dir) from None
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _raise_keyboard_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def save_model(model: Any, kind: str, run_dir: Path, replay_buffer: bool = False) -> Path:
    """Save the run's checkpoint atomically: ``team/`` (Coordinator.save) or ``model.zip`` (temp then rename)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    if kind == "team":
        return model.save(run_dir / TEAM_DIR, include_replay_buffers=replay_buffer)
    return save_single_checkpoint(model, run_dir, replay_buffer)


def _config_record(cfg: ResolvedConfig, **extra: Any) -> dict[str, Any]:
    return {
        "algo": cfg.algo,
        "env_id": cfg.env_id,
        "hyperparams_file": cfg.source,
        "hyperparams": to_plain(cfg.hyperparams),
        "env_kwargs": to_plain(cfg.env_kwargs),
        "model_kwargs": to_plain(cfg.model_kwargs),
        "noise": {"type": cfg.noise_type, "std": cfg.noise_std},
        "sb3_aen_version": __version__,
        "command": sys.argv,
        **to_plain(extra),
    }


def _write_config(run_dir: Path, cfg: ResolvedConfig, **extra: Any) -> None:
    atomic_write_json(run_dir / CONFIG_JSON, _config_record(cfg, **extra))
    atomic_write_yaml(run_dir / CONFIG_YAML, {cfg.env_id: cfg.hyperparams})


def _finish(run_dir: Path, manifest: dict[str, Any], model: Any, evaluator: PeriodicEvalCallback, t0: float) -> None:
    manifest["num_timesteps"] = int(model.num_timesteps)
    manifest["wall_s"] = round(time.time() - t0, 2)
    manifest["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    manifest["first_success_timesteps"] = evaluator.first_success_timesteps
    if evaluator.evaluations:
        manifest["final_evaluation"] = evaluator.evaluations[-1]
    if evaluator.best is not None:
        manifest["best_evaluation"] = evaluator.best
    manifest["status"] = "complete"
    write_manifest(run_dir, manifest)


def _stage_marks(final: Path, work: Path, snapshot_freq: int) -> dict[str, Any]:
    """Manifest entries a resumed run must know: the run an --overwrite replaces once complete, the snapshots."""
    marks: dict[str, Any] = {}
    if work != final:
        marks["replaces"] = str(final.resolve())
    if snapshot_freq:
        marks["snapshot_freq"] = int(snapshot_freq)
    return marks


# -- public workflows -------------------------------------------------------------------------------------------------
def train_run(
    algo: str,
    seed: int | None,
    timesteps: int | None,
    out_dir: str | os.PathLike,
    backend: str = "mujoco",
    env_kwargs: Mapping[str, Any] | None = None,
    model_kwargs: Mapping[str, Any] | None = None,
    *,
    env: str = "two_arm_lift",
    n_envs: int | None = None,
    hyperparams: str | os.PathLike | Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | Iterable[str] | None = None,
    eval_freq: int = 5000,
    eval_episodes: int = 1,
    progress_bar: bool = False,
    overwrite: bool = False,
    verbose: int = 0,
    device: str = "cpu",
    snapshot_freq: int = 0,
) -> Path:
    """Train one run and write its run folder (see :mod:`sb3_aen.workflows.runs`); returns the folder.

    :param algo: ``"aen_td3"``, ``"itd3"`` or ``"td3"``.
    :param seed: random seed (agent k of a team gets ``seed + k``).
    :param timesteps: env steps (joint steps for a team); ``None``: the file's ``n_timesteps``.
    :param out_dir: the run folder (refused if it exists and is not empty, unless ``overwrite``).
    :param backend: ``"mujoco"`` (fast) or ``"robosuite"`` (reference) for the two-arm lift.
    :param env_kwargs: env arguments on top of the file's ``env_kwargs`` (``horizon``, ``delta``, ...).
    :param model_kwargs: model constructor arguments on top of the file (``learning_starts``, ``policy_kwargs``...).
    :param env: ``"two_arm_lift"`` or ``"cooperative"`` (the fast bar-lift).
    :param n_envs: parallel envs (``td3`` only; ``SubprocVecEnv`` when > 1); ``None``: the file's ``n_envs`` or 1.
    :param hyperparams: an rl-zoo3 hyperparameter file (default ``zoo_hyperparams/<algo>.yml``) or the entry as a dict.
    :param overrides: ``--set`` overrides (``{"learning_rate": 3e-4}`` or ``["learning_rate=3e-4"]``).
    :param eval_freq: noise-free evaluation every this many steps (and at the end), into ``evaluations.csv/json``.
    :param snapshot_freq: keep the checkpoint of every evaluation at a multiple of this many steps as a run folder
        ``RUN/snapshots/<steps>/`` (0: none); a multiple of ``eval_freq``. Kept in the manifest for ``--resume``.
    :param eval_episodes: episodes per evaluation (1 suffices for the deterministic two-arm lift).
    :param progress_bar: show a progress bar.
    :param overwrite: replace an existing run folder (only once the new run completes).
    :param verbose: SB3 verbosity.
    :param device: torch device.
    :raises ConfigError: bad input, before anything is written.
    :raises TrainingStopped: Ctrl-C; the folder then holds a resumable checkpoint.
    """
    algo, env = check_algo(algo), check_env(env)
    backend = check_backend(backend)
    # Plain-data model kwargs join the hyperparameters (so config.yml reproduces the run); objects such as an
    # ActionNoise instance go to the constructor as they are and are recorded by their repr.
    plain = {k: v for k, v in dict(model_kwargs or {}).items() if _is_plain(v)}
    objects = {k: v for k, v in dict(model_kwargs or {}).items() if k not in plain}
    if overrides is not None and not isinstance(overrides, Mapping):
        overrides = parse_overrides(overrides)
    cfg = resolve_run_config(algo, env, hyperparams, {**dict(overrides or {}), **plain}, env_kwargs)
    if timesteps is None:
        timesteps = cfg.timesteps
    if timesteps is None or int(timesteps) != timesteps or timesteps < 1:
        raise ConfigError(f"timesteps must be a positive integer, got {timesteps!r}")
    timesteps = int(timesteps)
    n_envs = int(n_envs if n_envs is not None else cfg.n_envs)
    if n_envs < 1:
        raise ConfigError(f"--n-envs must be >= 1, got {n_envs}")
    if eval_episodes < 1:
        raise ConfigError(f"eval_episodes must be >= 1, got {eval_episodes}")
    if snapshot_freq < 0 or (snapshot_freq and snapshot_freq % eval_freq):
        raise ConfigError(f"snapshot_freq must be 0 or a multiple of eval_freq ({eval_freq}), got {snapshot_freq}")
    out = Path(out_dir)
    # Refuse an existing run before building anything.
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise RunError(f"{out} already exists and is not empty; choose another --out or pass --overwrite")
    kind = ALGOS[algo]["kind"]
    model, train_env = build_model(cfg, env, backend, seed, n_envs, None, verbose, objects, device)
    eval_env = (
        make_parallel_env(env, backend, cfg.env_kwargs) if kind == "team" else make_single_env(env, backend, cfg.env_kwargs)
    )
    final, work = prepare_run_dir(out, overwrite)
    _set_tensorboard(model, kind, work / TB_DIR)
    t0 = time.time()
    manifest = new_manifest(algo, env, backend, seed, timesteps, n_envs=n_envs)
    manifest.update(_stage_marks(final, work, snapshot_freq))
    _write_config(work, cfg, seed=seed, timesteps=timesteps, backend=backend, env=env, n_envs=n_envs, model_objects=objects)
    write_manifest(work, manifest)
    callbacks, evaluator = _callbacks(work, kind, eval_env, eval_freq, eval_episodes, snapshot_freq=snapshot_freq)
    try:
        _learn(model, kind, timesteps, callbacks, work, progress_bar, reset=True)
    except TrainingStopped as stop:
        manifest.update(status="interrupted", num_timesteps=int(model.num_timesteps))
        write_manifest(work, manifest)
        if work != final:
            raise TrainingStopped(work, replaces=final) from stop
        raise
    finally:
        eval_env.close()
    save_model(model, kind, work)
    _finish(work, manifest, model, evaluator, t0)
    train_env.close()
    return commit_run_dir(final, work)


def _is_plain(value: Any) -> bool:
    if value is None or isinstance(value, (bool, int, float, str)):
        return True
    if isinstance(value, (list, tuple)):
        return all(_is_plain(v) for v in value)
    if isinstance(value, Mapping):
        return all(isinstance(k, str) and _is_plain(v) for k, v in value.items())
    return False


def _set_tensorboard(model: Any, kind: str, folder: Path) -> None:
    # Set after building so that a failed build never creates folders.
    models = model.models.values() if kind == "team" else [model]
    for m in models:
        m.tensorboard_log = str(folder)


def _load_for_training(run: RunInfo, env: Any, kind: str, replay_buffer: bool) -> Any:
    if kind == "team":
        from sb3_aen.multiagent import Coordinator

        team = load_run_policy(run, env)
        if replay_buffer:
            for agent, entry in Coordinator.read_manifest(run.model_path)["files"].items():
                if entry.get("replay_buffer"):
                    team.models[agent].load_replay_buffer(run.model_path / entry["replay_buffer"])
        return team
    from sb3_aen.td3 import TD3

    try:
        model = TD3.load(run.model_path, env=env, device="cpu")
    except ValueError as exc:
        from sb3_aen.workflows.evaluation import SpaceMismatchError

        raise SpaceMismatchError(f"{run.model_path}: {str(exc).splitlines()[0]}") from None
    rb = run.path / REPLAY_BUFFER
    if replay_buffer and rb.is_file():
        model.load_replay_buffer(rb)
    return model


class _PauseTraining(BaseCallback):
    """Collect ``steps`` transitions with the loaded policy (plus its noise) before gradient steps resume.

    A fine-tuned checkpoint comes without its replay buffer; training on the first few transitions alone
    would overfit them. ``gradient_steps = 0`` keeps SB3's own loop collecting with the trained policy (a
    larger ``learning_starts`` would replace it by random warm-up actions instead).
    """

    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps = int(steps)
        self._saved: dict[int, int] = {}
        self._start = 0

    def _models(self) -> list[Any]:
        return list(self.model.models.values()) if hasattr(self.model, "models") else [self.model]

    def _on_training_start(self) -> None:
        self._start = int(self.model.num_timesteps)
        if self.steps > 0:
            for m in self._models():
                self._saved[id(m)] = m.gradient_steps
                m.gradient_steps = 0

    def _restore(self) -> None:
        for m in self._models():
            if id(m) in self._saved:
                m.gradient_steps = self._saved.pop(id(m))

    def _on_step(self) -> bool:
        if self._saved and self.num_timesteps - self._start >= self.steps:
            self._restore()
        return True

    def _on_training_end(self) -> None:
        self._restore()


def finetune_run(  # noqa: C901 - checks, then one learn() per stage
    run_dir: str | os.PathLike,
    deltas: Sequence[float] = (0.015, 0.01),
    timesteps: int = 200_000,
    out_dir: str | os.PathLike | None = None,
    *,
    refill_steps: int | None = None,
    eval_freq: int = 5000,
    eval_episodes: int = 1,
    progress_bar: bool = False,
    overwrite: bool = False,
    verbose: int = 0,
) -> Path:
    """The tightened-delta stage (paper section 3.3): continue a trained run at each delta in turn.

    The checkpoint of ``run_dir`` keeps training for ``timesteps`` steps at ``deltas[0]``, then ``timesteps`` at
    ``deltas[1]``, ... (the paper: 200,000 at 0.015, then at 0.01), with the delta changed on the live env by
    :class:`~sb3_aen.callbacks.DeltaScheduleCallback`. The result is a new run folder (default
    ``<run>_ft<d1>-<d2>``) whose checkpoint is the last stage's; each stage's checkpoint is kept under
    ``stages/delta_<d>/``. The first ``refill_steps`` (default: the run's ``learning_starts``) only collect
    data with the trained policy, since the checkpoint has no replay buffer.

    :return: the new run folder.
    """
    run = read_run(run_dir)
    if not deltas:
        raise ConfigError("give at least one --delta")
    deltas = [check_delta(d) for d in deltas]
    if run.env != "two_arm_lift":
        raise ConfigError(f"{run.path}: fine-tuning changes the two-arm lift's delta; this run is on the {run.env} env")
    if int(timesteps) != timesteps or timesteps < 1:
        raise ConfigError(f"--timesteps must be a positive integer, got {timesteps!r}")
    timesteps = int(timesteps)
    out = (
        Path(out_dir) if out_dir is not None else run.path.with_name(f"{run.path.name}_ft{'-'.join(f'{d:g}' for d in deltas)}")
    )
    if out.resolve() == run.path.resolve():
        raise ConfigError("the fine-tuned run needs its own --out folder (the parent run is never overwritten)")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise RunError(f"{out} already exists and is not empty; choose another --out or pass --overwrite")
    kind = run.kind
    raw = copy.deepcopy(run.config.get("hyperparams") or {})
    raw.setdefault("env_kwargs", {})
    # The run's config holds the final (tightest) limit, which evaluate/export/deploy then use; each stage
    # sets its own delta on the live envs when it starts.
    raw["env_kwargs"] = {**raw["env_kwargs"], "delta": deltas[-1]}
    cfg = resolve_hyperparams(run.algo, ENVS[run.env], raw, source=run.config.get("hyperparams_file"))
    if kind == "team":
        train_env: Any = make_parallel_env(run.env, run.backend, cfg.env_kwargs)
        eval_env: Any = make_parallel_env(run.env, run.backend, cfg.env_kwargs)
    else:
        from stable_baselines3.common.env_util import make_vec_env

        train_env = make_vec_env(env_factory(run.env, run.backend, cfg.env_kwargs), n_envs=1, seed=run.seed)
        eval_env = make_single_env(run.env, run.backend, cfg.env_kwargs)
    model = _load_for_training(run, train_env, kind, replay_buffer=False)
    if refill_steps is None:
        refill_steps = int(cfg.model_kwargs.get("learning_starts", 0))
    final, work = prepare_run_dir(out, overwrite, protect=[run.path])
    _set_tensorboard(model, kind, work / TB_DIR)
    t0 = time.time()
    total = timesteps * len(deltas)
    manifest = new_manifest(
        run.algo,
        run.env,
        run.backend,
        run.seed,
        total,
        n_envs=1,
        parent=str(run.path),
        parent_num_timesteps=run.num_timesteps,
        deltas=deltas,
        stage_timesteps=timesteps,
        stages=[],
    )
    _write_config(
        work,
        cfg,
        seed=run.seed,
        timesteps=total,
        backend=run.backend,
        env=run.env,
        n_envs=1,
        finetune={"parent": str(run.path), "deltas": deltas, "stage_timesteps": timesteps, "refill_steps": refill_steps},
    )
    write_manifest(work, manifest)
    metrics = TaskMetricsCallback(work / EPISODES_CSV)
    evaluator = PeriodicEvalCallback(
        make_eval_fn(kind, eval_env, eval_episodes),
        eval_freq=eval_freq,
        csv_path=work / EVALUATIONS_CSV,
        json_path=work / EVALUATIONS_JSON,
        at_end=True,
    )
    try:
        for k, delta in enumerate(deltas):
            # One learn() per stage, so that each stage ends with its own checkpoint and evaluation; the
            # delta changes on the live envs (training and evaluation) when the stage starts.
            callbacks: list[BaseCallback] = [DeltaScheduleCallback({0: delta}, envs=[eval_env], verbose=verbose)]
            if k == 0:
                callbacks.append(_PauseTraining(refill_steps))
            callbacks += [metrics, evaluator]
            _learn(model, kind, timesteps, callbacks, work, progress_bar, reset=False)
            stage_dir = work / "stages" / f"delta_{delta:g}"
            stage_dir.mkdir(parents=True, exist_ok=True)
            save_model(model, kind, stage_dir)
            manifest["stages"].append(
                {
                    "delta": delta,
                    "num_timesteps": int(model.num_timesteps),
                    "evaluation": evaluator.evaluations[-1] if evaluator.evaluations else None,
                }
            )
            write_manifest(work, manifest)
    except TrainingStopped:
        manifest.update(status="interrupted", num_timesteps=int(model.num_timesteps))
        write_manifest(work, manifest)
        raise
    finally:
        eval_env.close()
    save_model(model, kind, work)
    _finish(work, manifest, model, evaluator, t0)
    train_env.close()
    return commit_run_dir(final, work)


def resume_run(run_dir: str | os.PathLike, progress_bar: bool = False, eval_freq: int = 5000, eval_episodes: int = 1) -> Path:
    """Continue an interrupted run (status ``interrupted``) to its requested timesteps, with its replay buffer."""
    run = read_run(run_dir)
    if run.status == "complete":
        raise RunError(f"{run.path} is complete ({run.num_timesteps} steps); nothing to resume (fine-tune it instead)")
    if "parent" in run.manifest:
        raise RunError(
            f"{run.path} is an interrupted fine-tune; rerun `sb3-aen finetune` from its parent {run.manifest['parent']}"
        )
    kind = run.kind
    repairs = prepare_resume(run.path, kind)
    raw = run.config.get("hyperparams") or {}
    cfg = resolve_hyperparams(run.algo, ENVS[run.env], raw, source=run.config.get("hyperparams_file"))
    if kind == "team":
        train_env: Any = make_parallel_env(run.env, run.backend, cfg.env_kwargs)
        eval_env: Any = make_parallel_env(run.env, run.backend, cfg.env_kwargs)
    else:
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

        n_envs = int(run.manifest.get("n_envs", 1))
        train_env = make_vec_env(
            env_factory(run.env, run.backend, cfg.env_kwargs),
            n_envs=n_envs,
            seed=run.seed,
            vec_env_cls=SubprocVecEnv if n_envs > 1 else DummyVecEnv,
        )
        eval_env = make_single_env(run.env, run.backend, cfg.env_kwargs)
    model = _load_for_training(run, train_env, kind, replay_buffer=True)
    learners = model.models if kind == "team" else {None: model}
    if any(m.num_timesteps < m.learning_starts for m in learners.values()):
        # interrupted during the warm-up: the rest of it uses the same behaviour policy (it is never saved)
        scene_and_start = (lambda: _team_scene_and_start(train_env)) if kind == "team" else (
            lambda: _single_scene_and_start(train_env))
        _attach_warmup_policy(cfg, run.env, learners, scene_and_start)
    remaining = int(run.manifest["timesteps"]) - int(model.num_timesteps)
    manifest = dict(run.manifest)
    manifest.update(status="running", resumed_from=int(model.num_timesteps))
    if repairs:
        manifest["repairs"] = [*manifest.get("repairs", []), *repairs]
    write_manifest(run.path, manifest)
    _set_tensorboard(model, kind, run.path / TB_DIR)
    t0 = time.time() - float(run.manifest.get("wall_s", 0.0))
    callbacks, evaluator = _callbacks(run.path, kind, eval_env, eval_freq, eval_episodes,
                                      snapshot_freq=int(run.manifest.get("snapshot_freq", 0)))
    try:
        if remaining > 0:
            _learn(model, kind, remaining, callbacks, run.path, progress_bar, reset=False)
    except TrainingStopped:
        manifest.update(status="interrupted", num_timesteps=int(model.num_timesteps))
        write_manifest(run.path, manifest)
        raise
    finally:
        eval_env.close()
    save_model(model, kind, run.path)
    for done in (REPLAY_BUFFER, CHECKPOINT_JSON):  # complete: no longer a resumable checkpoint
        (run.path / done).unlink(missing_ok=True)
    replaces = manifest.pop("replaces", None)
    _finish(run.path, manifest, model, evaluator, t0)
    train_env.close()
    return _take_replaced_place(run.path, replaces) if replaces else run.path


def _take_replaced_place(run_dir: Path, replaces: str) -> Path:
    """An interrupted ``--overwrite``, now complete, takes the place of the run it was started to replace."""
    target = Path(replaces)
    if target.exists() and any(target.iterdir()):
        check_replaceable(target, "run", protect=[])
    else:
        target.mkdir(parents=True, exist_ok=True)
    return commit_run_dir(target, run_dir)


def remove_partial(path: str | os.PathLike) -> None:
    """Delete an unfinished run folder (used by :func:`run_seeds` before rerunning a seed)."""
    shutil.rmtree(path, ignore_errors=True)


__all__ = [
    "TrainingStopped",
    "build_model",
    "finetune_run",
    "resolve_run_config",
    "resume_run",
    "summarize",
    "train_run",
]
