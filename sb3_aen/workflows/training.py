"""Training workflows: one run (:func:`train_run`), the tightened-delta stage (:func:`finetune_run`), resuming an
interrupted run (:func:`resume_run`). ``sb3-aen train`` / ``finetune`` are thin wrappers of these.

All three are the same skeleton: check the input, get a :class:`~sb3_aen.workflows.learners.Learner` (built, or
loaded from a run folder), write the run's config and manifest, run one or more :class:`_Stage` (one ``learn``
each) through :func:`_run_stages` (the one place an interrupt is turned into a resumable run), save, finish.
Which learner an algorithm gets (a team of models, or one centralized model) is the registry's ``kind``.
"""

from __future__ import annotations

import copy
import math
import os
import shutil
import signal
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from sb3_aen.envs.two_arm_lift.task import validate_force_limit
from sb3_aen.workflows.run_callbacks import (
    DeltaScheduleCallback,
    ForceLimitCallback,
    PeriodicEvalCallback,
    TaskMetricsCallback,
    models_of,
)
from sb3_aen.common.files import replace_folder, temp_folder
from sb3_aen.common.interrupts import TrainingInterrupted
from sb3_aen.version import __version__
from sb3_aen.workflows.run_checkpoints import CHECKPOINT_JSON, REPLAY_BUFFER, prepare_resume
from sb3_aen.workflows.config import (
    ENVS,
    ConfigError,
    ResolvedConfig,
    apply_overrides,
    check_algo,
    check_backend,
    check_delta,
    check_env,
    check_seed,
    load_hyperparams,
    parse_overrides,
    resolve_hyperparams,
)
from sb3_aen.workflows.evaluation import evaluate_policy, summarize
from sb3_aen.workflows.holding_eval import (
    eval_start_indices,
    nominal_env_kwargs,
    resolve_eval_starts,
    starts_env_kwargs,
    starts_summary,
)
from sb3_aen.workflows.io import atomic_write_json, atomic_write_yaml, read_json, to_plain
from sb3_aen.workflows.learners import LEARNERS, Learner, learner_class
from sb3_aen.workflows.locks import run_lock
from sb3_aen.workflows.runs import (
    BEST_DIR,
    CONFIG_JSON,
    CONFIG_YAML,
    EPISODES_CSV,
    EVALUATIONS_CSV,
    EVALUATIONS_JSON,
    RUN_MANIFEST,
    SNAPSHOTS_DIR,
    STAGES_DIR,
    TB_DIR,
    RunError,
    RunInfo,
    check_replaceable,
    check_run_out,
    commit_run_dir,
    new_manifest,
    prepare_run_dir,
    read_run,
    write_manifest,
)


class TrainingStopped(TrainingInterrupted):
    """Ctrl-C / SIGTERM stopped a workflow; ``run_dir`` holds a resumable checkpoint (``sb3-aen train --resume``).

    The workflows' form of :class:`~sb3_aen.common.interrupts.TrainingInterrupted` (what every learner raises),
    naming the run folder and the command that continues it.
    """

    def __init__(self, run_dir: Path, replaces: Path | None = None, signum: int = signal.SIGINT) -> None:
        super().__init__(signum, str(run_dir))
        text = f"training interrupted; resumable checkpoint in {run_dir} (continue: sb3-aen train --resume {run_dir})"
        if replaces is not None:
            text += f"; the run it is to replace, {replaces}, is untouched until the resumed run completes"
        self.args = (text,)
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
    """``(model, train_env)``: a team :class:`~sb3_aen.Coordinator` on a ``ParallelEnv``, or one SB3 model (our
    ``sb3_aen.TD3``) on a VecEnv, as the registry says. ``model_kwargs`` override the file's constructor arguments."""
    learner = _build_learner(cfg, env, backend, seed, n_envs, tensorboard_log, verbose, model_kwargs, device)
    return learner.model, learner.train_env


def _build_learner(
    cfg: ResolvedConfig, env: str, backend: str, seed: int | None, n_envs: int, tensorboard_log: str | None,
    verbose: int, model_kwargs: Mapping[str, Any] | None, device: str,
) -> Learner:
    kwargs = {**cfg.model_kwargs, **dict(model_kwargs or {})}
    kwargs.setdefault("device", device)
    return learner_class(cfg.algo).build(cfg, env, backend, seed, n_envs, tensorboard_log, verbose, kwargs)


def make_eval_fn(kind: str, eval_env: Any, episodes: int = 1, seed: int | None = 0, starts_env: Any = None,
                 starts: int = 0) -> Any:
    """``model -> summary dict`` for :class:`~sb3_aen.callbacks.PeriodicEvalCallback` (noise-free): ``episodes``
    from the nominal start on ``eval_env``, and with ``starts`` one episode from each of the last ``starts`` entries
    of ``starts_env``'s bank (:mod:`sb3_aen.workflows.holding_eval`: ``starts``, ``starts_lifted``,
    ``starts_success_rate``)."""
    if starts and starts_env is None:
        raise ValueError("starts > 0 needs a starts_env (the training env built with perturbed starts)")

    def evaluate(model: Any) -> dict[str, Any]:
        result = evaluate_policy(model, eval_env, kind, episodes, seed=seed)
        result.pop("episode_records", None)
        deltas = [getattr(getattr(eval_env, "unwrapped", eval_env), "delta", None)]
        result["delta"] = deltas[0] if isinstance(deltas[0], (int, float)) else None
        if starts:
            result.update(starts_summary(evaluate_policy(model, starts_env, kind, seeds=eval_start_indices(starts))))
        return result

    return evaluate


# what a run's manifest says about the whole run, not about its best checkpoint
_NOT_OF_BEST = ("wall_s", "finished_at", "first_success_timesteps", "final_evaluation", "best_evaluation")


def write_stage_run_files(folder: Path, run_dir: Path, stage: Mapping[str, Any]) -> None:
    """Make ``folder`` (holding one fine-tune stage's checkpoint) a run folder of its own: the fine-tune's config
    with the stage's delta and force limit (the run's config holds the last stage's), and a complete manifest.
    ``sb3-aen evaluate RUN/stages/<stage>`` then judges the stage at its own limits, and export/share take it."""
    config = copy.deepcopy(read_json(run_dir / CONFIG_JSON))
    kwargs_of = [config.setdefault("env_kwargs", {}), config.setdefault("hyperparams", {}).setdefault("env_kwargs", {})]
    for kwargs in kwargs_of:
        kwargs["delta"] = stage["delta"]
        if "force_limit" in stage:
            kwargs["force_limit"] = stage["force_limit"]
    atomic_write_json(folder / CONFIG_JSON, config)
    atomic_write_yaml(folder / CONFIG_YAML, {config["env_id"]: config["hyperparams"]})
    manifest = {k: v for k, v in read_json(run_dir / RUN_MANIFEST).items() if k not in (*_NOT_OF_BEST, "stages")}
    manifest.update(num_timesteps=int(stage["num_timesteps"]), status="complete", stage_of_run=True,
                    final_evaluation=stage.get("evaluation"))
    write_manifest(folder, manifest)  # last: the mark of a complete copy


def _make_starts_env(learner: Learner | type[Learner], env: str, backend: str, env_kwargs: Mapping[str, Any],
                     eval_starts: int) -> Any:
    """The env instance of the evaluation's perturbed starts (None without them)."""
    return learner.make_env(env, backend, starts_env_kwargs(env_kwargs)) if eval_starts else None


def _callbacks(
    run_dir: Path,
    kind: str,
    eval_env: Any,
    eval_freq: int,
    eval_episodes: int,
    extra: Sequence[BaseCallback] = (),
    snapshot_freq: int = 0,
    starts_env: Any = None,
    eval_starts: int = 0,
) -> tuple[list[BaseCallback], PeriodicEvalCallback]:
    def save_checkpoint_folder(model: Any, row: Any, folder: Path, **marks: Any) -> None:
        # a run folder of its own (config + manifest), so evaluate, export, share and finetune take it like any run;
        # built beside it and swapped in as one unit (a kill mid-save leaves the previous one whole, never a model of
        # one step count beside a manifest of another); its manifest is written last: the mark of a complete copy
        tmp = temp_folder(folder)
        try:
            save_model(model, kind, tmp)
            for name in (CONFIG_JSON, CONFIG_YAML):
                shutil.copy2(run_dir / name, tmp / name)
            manifest = {k: v for k, v in read_json(run_dir / RUN_MANIFEST).items() if k not in _NOT_OF_BEST}
            manifest.update(num_timesteps=int(row["timesteps"]), status="complete", final_evaluation=row, **marks)
            write_manifest(tmp, manifest)
            replace_folder(tmp, folder)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def save_best(model: Any, row: Any) -> None:
        # The checkpoint of the best noise-free evaluation (SB3 EvalCallback's best_model): the lift's policies
        # can lose a lift later in training, so the end-of-training model is not always the one to ship. "Best"
        # ranks the perturbed starts held first (callbacks.evaluation_rank).
        save_checkpoint_folder(model, row, run_dir / BEST_DIR, best_of_run=True)

    def save_snapshot(model: Any, row: Any) -> None:
        # checkpoints along the way (RUN/snapshots/<steps>/), for "the smallest budget at which it holds"
        steps = int(row["timesteps"])
        if snapshot_freq and steps % snapshot_freq == 0:
            save_checkpoint_folder(model, row, run_dir / SNAPSHOTS_DIR / str(steps), snapshot_of_run=True)

    evaluator = PeriodicEvalCallback(
        make_eval_fn(kind, eval_env, eval_episodes, starts_env=starts_env, starts=eval_starts),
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


def save_model(model: Any, kind: str, run_dir: Path, replay_buffer: bool = False) -> Path:
    """Save the run's checkpoint atomically: ``team/`` (Coordinator.save) or ``model.zip`` (temp then rename)."""
    return LEARNERS[kind](model, None).save(run_dir, replay_buffer=replay_buffer)


def _load_learner(learner_cls: type[Learner], run: RunInfo, train_env: Any, eval_env: Any, replay_buffer: bool) -> Learner:
    try:
        return learner_cls.load(run, train_env, replay_buffer=replay_buffer)
    except BaseException:
        train_env.close()
        eval_env.close()
        raise


@dataclass
class _Stage:
    """One ``learn`` of a workflow: ``timesteps`` more steps with ``callbacks``, then ``after()``."""

    timesteps: int
    callbacks: list[BaseCallback]
    reset: bool = False
    after: Callable[[], None] | None = None


def _run_stages(
    learner: Learner, run_dir: Path, manifest: dict[str, Any], stages: Sequence[_Stage], eval_env: Any,
    progress_bar: bool, replaces: Path | None = None,
) -> None:
    """The loop train, finetune and resume share: run each stage; on Ctrl-C / SIGTERM the learner has saved a
    resumable checkpoint into ``run_dir``, the manifest says ``interrupted`` and :class:`TrainingStopped` is raised.
    The evaluation env is closed either way (the caller saves the final checkpoint and closes the learner)."""
    try:
        for stage in stages:
            if stage.timesteps > 0:
                learner.learn(stage.timesteps, stage.callbacks, run_dir, progress_bar, stage.reset)
            if stage.after is not None:
                stage.after()
    except TrainingInterrupted as stop:
        manifest.update(status="interrupted", num_timesteps=learner.num_timesteps)
        write_manifest(run_dir, manifest)
        raise TrainingStopped(run_dir, replaces=replaces, signum=stop.signum) from None
    except Exception as exc:
        _mark_failed(run_dir, manifest, learner, exc)
        raise
    finally:
        eval_env.close()


def _mark_failed(run_dir: Path, manifest: dict[str, Any], learner: Learner, exc: Exception) -> None:
    """Training raised: the manifest says ``failed`` and why, not ``running`` (a run no process trains any more)."""
    lines = str(exc).strip().splitlines()
    manifest.update(status="failed", num_timesteps=learner.num_timesteps,
                    error=f"{type(exc).__name__}: {lines[0] if lines else ''}".rstrip(": "))
    try:
        write_manifest(run_dir, manifest)
    except OSError:  # e.g. the disk that made training fail: the original error is the one to report
        pass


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


def _finish(run_dir: Path, manifest: dict[str, Any], learner: Learner, evaluator: PeriodicEvalCallback, t0: float) -> None:
    """The run is complete (its final checkpoint saved): the manifest's results, the training env closed."""
    manifest["num_timesteps"] = learner.num_timesteps
    manifest["wall_s"] = round(time.time() - t0, 2)
    manifest["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    manifest["first_success_timesteps"] = evaluator.first_success_timesteps
    if evaluator.evaluations:
        manifest["final_evaluation"] = evaluator.evaluations[-1]
    if evaluator.best is not None:
        manifest["best_evaluation"] = evaluator.best
    manifest["status"] = "complete"
    write_manifest(run_dir, manifest)
    learner.close()


def _stage_marks(final: Path, work: Path, snapshot_freq: int, eval_freq: int | None = None,
                 eval_episodes: int | None = None, eval_starts: int = 0) -> dict[str, Any]:
    """Manifest entries a resumed run must know: the run an --overwrite replaces once complete, the snapshots, and
    its evaluation schedule (a resume keeps evaluating as the run did, not at a command's default)."""
    marks: dict[str, Any] = {}
    if eval_freq is not None:
        marks.update(eval_freq=int(eval_freq), eval_episodes=int(eval_episodes or 1), eval_starts=int(eval_starts))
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
    eval_starts: int | None = None,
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
    :param hyperparams: an rl-zoo3 hyperparameter file (default ``sb3_aen/presets/<algo>.yml``) or the entry as a dict.
    :param overrides: ``--set`` overrides (``{"learning_rate": 3e-4}`` or ``["learning_rate=3e-4"]``).
    :param eval_freq: noise-free evaluation every this many steps (and at the end), into ``evaluations.csv/json``.
    :param snapshot_freq: keep the checkpoint of every evaluation at a multiple of this many steps as a run folder
        ``RUN/snapshots/<steps>/`` (0: none); a multiple of ``eval_freq``. Kept in the manifest for ``--resume``.
    :param eval_episodes: episodes per evaluation (1 suffices for the deterministic two-arm lift).
    :param eval_starts: each evaluation also runs one episode from each of this many fixed perturbed starts
        (:mod:`~sb3_aen.workflows.holding_eval`), and ``best/`` is the evaluation that held the most of them;
        ``None``: the env's default (5 for the two-arm lift on the mujoco backend, else 0).
    :param progress_bar: show a progress bar.
    :param overwrite: replace an existing run folder (only once the new run completes).
    :param verbose: SB3 verbosity.
    :param device: torch device.
    :raises ConfigError: bad input, before anything is written.
    :raises TrainingStopped: Ctrl-C; the folder then holds a resumable checkpoint.
    """
    algo, env = check_algo(algo), check_env(env)
    backend = check_backend(backend)
    if seed is not None:
        seed = check_seed(seed)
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
    eval_starts = resolve_eval_starts(eval_starts, env, backend)
    if snapshot_freq < 0 or (snapshot_freq and snapshot_freq % eval_freq):
        raise ConfigError(f"snapshot_freq must be 0 or a multiple of eval_freq ({eval_freq}), got {snapshot_freq}")
    out = Path(out_dir)
    check_run_out(out, overwrite)  # refuse an existing (or a live) run before building anything
    learner = _build_learner(cfg, env, backend, seed, n_envs, None, verbose, objects, device)
    eval_env = learner.make_env(env, backend, nominal_env_kwargs(env, cfg.env_kwargs))
    starts_env = _make_starts_env(learner, env, backend, cfg.env_kwargs, eval_starts)
    final, work = prepare_run_dir(out, overwrite)
    learner.set_tensorboard(work / TB_DIR)
    t0 = time.time()
    manifest = new_manifest(algo, env, backend, seed, timesteps, n_envs=n_envs)
    manifest.update(_stage_marks(final, work, snapshot_freq, eval_freq, eval_episodes, eval_starts))
    _write_config(work, cfg, seed=seed, timesteps=timesteps, backend=backend, env=env, n_envs=n_envs, model_objects=objects)
    write_manifest(work, manifest)
    callbacks, evaluator = _callbacks(work, learner.kind, eval_env, eval_freq, eval_episodes, snapshot_freq=snapshot_freq,
                                      starts_env=starts_env, eval_starts=eval_starts)
    stages = [_Stage(timesteps, callbacks, reset=True)]
    with run_lock(work):  # from its first file on, no other process resumes, restarts or deletes this run
        _run_stages(learner, work, manifest, stages, eval_env, progress_bar, replaces=final if work != final else None)
        learner.save(work)
        _finish(work, manifest, learner, evaluator, t0)
    return commit_run_dir(final, work)


def _is_plain(value: Any) -> bool:
    if value is None or isinstance(value, (bool, int, float, str)):
        return True
    if isinstance(value, (list, tuple)):
        return all(_is_plain(v) for v in value)
    if isinstance(value, Mapping):
        return all(isinstance(k, str) and _is_plain(v) for k, v in value.items())
    return False


class _PauseTraining(BaseCallback):
    """Collect ``steps`` transitions with the loaded policy (plus its noise) before gradient steps resume.

    A fine-tuned checkpoint comes without its replay buffer; training on the first few transitions alone
    would overfit them. ``gradient_steps = 0`` keeps SB3's own loop collecting with the trained policy (a
    larger ``learning_starts`` would replace it by random warm-up actions instead).

    One instance serves every stage of a fine-tune: the refill counts from the first stage's start, so stages
    shorter than the refill keep collecting (issue 19: a second stage used to resume training on a buffer of a
    few hundred transitions and wreck a good team). Each stage's end restores ``gradient_steps``, so no
    checkpoint is ever saved paused.
    """

    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps = int(steps)
        self._saved: dict[int, int] = {}
        self._start: int | None = None

    def _refilling(self) -> bool:
        return self._start is not None and self.num_timesteps - self._start < self.steps

    def _on_training_start(self) -> None:
        if self._start is None:
            self._start = int(self.model.num_timesteps)
        if self.steps > 0 and self._refilling():
            for m in models_of(self.model):
                self._saved.setdefault(id(m), m.gradient_steps)
                m.gradient_steps = 0

    def _restore(self) -> None:
        for m in models_of(self.model):
            if id(m) in self._saved:
                m.gradient_steps = self._saved.pop(id(m))

    def _on_step(self) -> bool:
        if self._saved and not self._refilling():
            self._restore()
        return True

    def _on_training_end(self) -> None:
        self._restore()


def _check_force_limits(force_limits: Sequence[float | None] | None, stages: int) -> list[float | None] | None:
    """One handle-force limit per stage (a single value applies to all), each > 0 newtons; None: no limit."""
    if force_limits is None:
        return None
    limits = list(force_limits)
    if len(limits) == 1:
        limits = limits * stages
    if len(limits) != stages:
        raise ConfigError(f"give one --force-limit for all stages or one per --delta ({stages}), got {len(limits)}")
    try:
        return [validate_force_limit(f) for f in limits]
    except ValueError as exc:
        raise ConfigError(f"--force-limit: {exc}") from None


def _check_tightening(flag: str, limits: Sequence[float], unit: str, first: str) -> None:
    """A fine-tune tightens: each stage's limit is at most the one before it (the first compared with ``first``)."""
    for k in range(1, len(limits)):
        if limits[k] > limits[k - 1]:
            before = first if k == 1 else f"stage {k - 1}'s {limits[k - 1]:g} {unit}"
            raise ConfigError(f"{flag}: stage {k}'s {limits[k]:g} {unit} is looser than {before}; a fine-tune tightens "
                              "the limits (train a new run for a looser one)")


def _check_finetune(
    run: RunInfo, deltas: Sequence[float], timesteps: int, noise: str, out_dir: str | os.PathLike | None, overwrite: bool,
    force_limits: list[float | None] | None = None,
) -> tuple[list[float], int, Path]:
    """``finetune_run``'s input checked before anything is built: ``(deltas, timesteps, out folder)``."""
    if not deltas:
        raise ConfigError("give at least one --delta")
    deltas = [check_delta(d) for d in deltas]
    if run.env != "two_arm_lift":
        raise ConfigError(f"{run.path}: fine-tuning changes the two-arm lift's delta; this run is on the {run.env} env")
    own = float((run.config.get("env_kwargs") or {}).get("delta", 0.02))
    _check_tightening("--delta", [own, *deltas], "m", f"the run's own {own:g} m")
    if force_limits is not None:
        own_force = (run.config.get("env_kwargs") or {}).get("force_limit")
        _check_tightening("--force-limit", [math.inf if f is None else f for f in
                                            [own_force, *force_limits]], "N",
                          "the run's own " + ("(none)" if own_force is None else f"{own_force:g} N"))
    if int(timesteps) != timesteps or timesteps < 1:
        raise ConfigError(f"--timesteps must be a positive integer, got {timesteps!r}")
    if noise not in FINETUNE_NOISE:
        raise ConfigError(f"--noise must be one of {', '.join(FINETUNE_NOISE)}, got {noise!r}")
    name = f"{run.path.name}_ft{'-'.join(f'{d:g}' for d in deltas)}"
    if force_limits is not None:
        name += "_f" + "-".join("none" if f is None else f"{f:g}" for f in force_limits)
    out = Path(out_dir) if out_dir is not None else run.path.with_name(name)
    if out.resolve() == run.path.resolve():
        raise ConfigError("the fine-tuned run needs its own --out folder (the parent run is never overwritten)")
    check_run_out(out, overwrite, protect=[run.path])
    return deltas, int(timesteps), out


FINETUNE_NOISE = ("scaled", "fixed")
"""``finetune_run(noise=...)``: exploration noise scaled with the limit, or the run's own in every stage."""


def finetune_run(
    run_dir: str | os.PathLike,
    deltas: Sequence[float] = (0.015, 0.01),
    timesteps: int = 200_000,
    out_dir: str | os.PathLike | None = None,
    *,
    refill_steps: int | None = None,
    noise: str = "scaled",
    eval_freq: int = 5000,
    eval_episodes: int = 1,
    progress_bar: bool = False,
    overwrite: bool = False,
    verbose: int = 0,
    force_limits: Sequence[float | None] | None = None,
    eval_starts: int | None = None,
) -> Path:
    """The tightened-delta stage (paper section 3.3): continue a trained run at each delta in turn.

    The checkpoint of ``run_dir`` keeps training for ``timesteps`` steps at ``deltas[0]``, then ``timesteps`` at
    ``deltas[1]``, ... (the paper: 200,000 at 0.015, then at 0.01), with the delta changed on the live env by
    :class:`~sb3_aen.callbacks.DeltaScheduleCallback`. The result is a new run folder (default
    ``<run>_ft<d1>-<d2>``) whose checkpoint is the last stage's; each stage's checkpoint is kept under
    ``stages/delta_<d>/`` as a run folder of its own at that stage's limits (``sb3-aen evaluate RUN/stages/<stage>``
    judges it). The first ``refill_steps`` (default: the run's ``learning_starts``) only collect
    data with the trained policy, since the checkpoint has no replay buffer.

    :param noise: ``"scaled"`` (default): each stage's exploration noise is the run's, scaled by delta / the run's
        delta (:class:`~sb3_aen.callbacks.DeltaScheduleCallback` ``scale_noise``); ``"fixed"``: the run's noise
        in every stage. Measured in docs/RESULTS.md ("Tightened-delta fine-tuning").
    :param force_limits: a handle-force limit (N) per stage, or one for all (beyond the paper: the distance limit
        does not bound squeezing, docs/results/handle_force.md); None (default): the run's own (none unless it
        was trained with one). Each stage's folder is then ``stages/delta_<d>_force_<f>/``.
    :param eval_starts: perturbed starts per evaluation, at each stage's limits (as :func:`train_run`; ``None``:
        the env's default).
    :return: the new run folder.
    """
    run = read_run(run_dir)
    limits = _check_force_limits(force_limits, len(deltas) if deltas else 0)
    deltas, timesteps, out = _check_finetune(run, deltas, timesteps, noise, out_dir, overwrite, limits)
    if refill_steps is not None and (isinstance(refill_steps, bool) or int(refill_steps) != refill_steps
                                     or refill_steps < 0):
        raise ConfigError(f"--refill-steps must be a whole number of steps >= 0, got {refill_steps!r}")
    raw = copy.deepcopy(run.config.get("hyperparams") or {})
    raw.setdefault("env_kwargs", {})
    # The run's config holds the final (tightest) limit, which evaluate/export/deploy then use; each stage
    # sets its own delta on the live envs when it starts.
    raw["env_kwargs"] = {**raw["env_kwargs"], "delta": deltas[-1]}
    if limits is not None:
        raw["env_kwargs"]["force_limit"] = limits[-1]
    cfg = resolve_hyperparams(run.algo, ENVS[run.env], raw, source=run.config.get("hyperparams_file"))
    eval_starts = resolve_eval_starts(eval_starts, run.env, run.backend)
    learner_cls = LEARNERS[run.kind]
    train_env = learner_cls.train_env_of(run, cfg, n_envs=1)  # a fine-tune runs one env (its manifest says so)
    eval_env = learner_cls.make_env(run.env, run.backend, nominal_env_kwargs(run.env, cfg.env_kwargs))
    starts_env = _make_starts_env(learner_cls, run.env, run.backend, cfg.env_kwargs, eval_starts)
    eval_envs = [eval_env] + ([starts_env] if starts_env is not None else [])  # each stage's limits reach both
    learner = _load_learner(learner_cls, run, train_env, eval_env, replay_buffer=False)
    learner.set_random_seed(run.seed)  # the same parent and settings give the same fine-tune
    if refill_steps is None:
        refill_steps = int(cfg.model_kwargs.get("learning_starts", 0))
    if timesteps * len(deltas) <= refill_steps:
        # measured (issue 19): such a fine-tune only refills the buffer, so it returns the parent's policy under a
        # new name; say so rather than let it pass for a fine-tuned team
        warnings.warn(
            f"{run.path}: {timesteps * len(deltas)} fine-tuning steps <= refill_steps={refill_steps}: the policy only "
            f"collects data and trains at most one gradient step (the result acts like its parent); give --timesteps above "
            f"{refill_steps // len(deltas)} or a smaller --refill-steps",
            RuntimeWarning,
            stacklevel=2,
        )
    final, work = prepare_run_dir(out, overwrite, protect=[run.path])
    learner.set_tensorboard(work / TB_DIR)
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
        eval_starts=eval_starts,
        **({} if limits is None else {"force_limits": limits}),
    )
    _write_config(
        work,
        cfg,
        seed=run.seed,
        timesteps=total,
        backend=run.backend,
        env=run.env,
        n_envs=1,
        finetune={"parent": str(run.path), "deltas": deltas, "stage_timesteps": timesteps, "refill_steps": refill_steps,
                  "noise": noise, **({} if limits is None else {"force_limits": limits})},
    )
    write_manifest(work, manifest)
    metrics = TaskMetricsCallback(work / EPISODES_CSV)
    evaluator = PeriodicEvalCallback(
        make_eval_fn(learner.kind, eval_env, eval_episodes, starts_env=starts_env, starts=eval_starts),
        eval_freq=eval_freq,
        csv_path=work / EVALUATIONS_CSV,
        json_path=work / EVALUATIONS_JSON,
        at_end=True,
    )

    def end_of_stage(delta: float, force_limit: float | None, limited: bool) -> Callable[[], None]:
        def save_stage() -> None:
            name = f"delta_{delta:g}" + (f"_force_{'none' if force_limit is None else f'{force_limit:g}'}" if limited else "")
            stage = {
                "delta": delta,
                "num_timesteps": learner.num_timesteps,
                "evaluation": evaluator.evaluations[-1] if evaluator.evaluations else None,
            }
            if limited:
                stage["force_limit"] = force_limit
            folder = work / STAGES_DIR / name
            tmp = temp_folder(folder)  # built beside it and swapped in whole, like best/ and the snapshots
            try:
                learner.save(tmp)
                write_stage_run_files(tmp, work, stage)
                replace_folder(tmp, folder)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
            manifest["stages"].append(stage)
            write_manifest(work, manifest)

        return save_stage

    # One learn() per stage, so that each stage ends with its own checkpoint and evaluation; the delta changes on
    # the live envs (training and evaluation) when the stage starts.
    refill = _PauseTraining(refill_steps)
    stage_limits = limits if limits is not None else [None] * len(deltas)
    stages = [
        _Stage(
            timesteps,
            [DeltaScheduleCallback({0: delta}, envs=eval_envs, verbose=verbose, scale_noise=noise == "scaled"),
             *([] if limits is None else [ForceLimitCallback(force_limit, envs=eval_envs, verbose=verbose)]),
             refill, metrics, evaluator],
            after=end_of_stage(delta, force_limit, limits is not None),
        )
        for delta, force_limit in zip(deltas, stage_limits, strict=True)
    ]
    with run_lock(work):
        _run_stages(learner, work, manifest, stages, eval_env, progress_bar)
        learner.save(work)
        _finish(work, manifest, learner, evaluator, t0)
    return commit_run_dir(final, work)


def resume_run(run_dir: str | os.PathLike, progress_bar: bool = False, eval_freq: int | None = None,
               eval_episodes: int | None = None, *, timesteps: int | None = None,
               fixed: Mapping[str, Any] | None = None, overrides: Mapping[str, Any] | Iterable[str] | None = None) -> Path:
    """Continue an interrupted run (status ``interrupted``, or ``running`` after a kill) to its requested timesteps,
    with its replay buffer. A checkpoint save that was cut short is repaired first (before the checkpoint is read:
    a team save killed between its two renames leaves no ``team/`` until then). One process at a time: a run
    another live process is training is refused (:class:`~sb3_aen.workflows.locks.RunBusy`).

    :param timesteps: a new total for the run (more than the steps it has), instead of the one it was started with.
    :param fixed: ``train`` options given with ``--resume`` (``{"algo": ..., "backend": ..., "env": ..., "seed": ...,
        "n_envs": ..., "hyperparams": ..., "out": ...}``; None: not given): each must be the run's own, or
        :class:`ConfigError` names it (the learner and its env are the run's; they used to be ignored silently).
    :param overrides: ``--set`` given with ``--resume``: refused unless each is the run's own value.
    """
    with run_lock(run_dir):
        return _resume_run(run_dir, progress_bar, eval_freq, eval_episodes, timesteps, fixed, overrides)


# `train` options a resume cannot change: the learner, its env and its folder are the run's own
_FIXED_ON_RESUME = {"algo": "--algo", "backend": "--backend", "env": "--env", "seed": "--seed", "n_envs": "--n-envs",
                    "hyperparams": "--hyperparams", "out": "--out"}


def _run_own(run: RunInfo, key: str, given: Any) -> bool:
    """Whether ``given`` (a ``train`` option) is what the run already has."""
    if key == "algo":
        return check_algo(given) == run.algo
    if key == "env":
        return check_env(given) == run.env
    if key in ("out", "hyperparams"):
        own = run.path if key == "out" else run.config.get("hyperparams_file")
        return own is not None and Path(given).resolve() == Path(own).resolve()
    if key == "n_envs":
        return int(given) == int(run.manifest.get("n_envs", 1))
    return given == getattr(run, key)


def check_resume_changes(run: RunInfo, fixed: Mapping[str, Any] | None,
                         overrides: Mapping[str, Any] | Iterable[str] | None) -> None:
    """Refuse, in one line naming them, the options given with ``--resume`` that would change the run."""
    refused = [f"{_FIXED_ON_RESUME[key]} {value}" for key, value in (fixed or {}).items()
               if key in _FIXED_ON_RESUME and value is not None and not _run_own(run, key, value)]
    if overrides is not None and not isinstance(overrides, Mapping):
        overrides = parse_overrides(overrides)
    raw = run.config.get("hyperparams") or {}
    refused += [f"--set {key}={value}" for key, value in (overrides or {}).items()
                if apply_overrides(raw, {key: value}) != raw]
    if refused:
        raise ConfigError(
            f"--resume {run.path}: {', '.join(refused)} cannot change on a resume (the learner, its env and its "
            f"hyperparameters are the run's: {run.algo} on {run.env}/{run.backend}); on a resume only --timesteps, "
            "--eval-freq and --eval-episodes apply; start a new run (or finetune this one) to change the others"
        )


def _best_on_disk(run_dir: Path) -> dict[str, Any] | None:
    """The evaluation ``best/`` holds, for a resumed run to rank against. A kill after a best/ save past the
    checkpoint leaves best/ ahead of the evaluations the resume keeps (trimmed to the checkpoint): ranked only
    against those, the resume would replace it by any model better than them, even one worse than best/'s."""
    try:
        best = read_run(run_dir / BEST_DIR)
    except (RunError, OSError, ValueError):
        return None
    row = best.manifest.get("final_evaluation")
    return dict(row) if best.status == "complete" and isinstance(row, Mapping) and "timesteps" in row else None


def _apply_resume_timesteps(run: RunInfo, learner: Learner, timesteps: int | None) -> int:
    """The run's total steps: its own, or ``timesteps`` where given (more than the steps it has; recorded)."""
    own = int(run.manifest["timesteps"])
    if timesteps is None or int(timesteps) == own:
        return own
    if isinstance(timesteps, bool) or int(timesteps) != timesteps or timesteps <= learner.num_timesteps:
        raise ConfigError(f"--timesteps {timesteps}: {run.path} already has {learner.num_timesteps} steps; give more "
                          "to continue it")
    config = read_json(run.path / CONFIG_JSON)
    config["timesteps"] = int(timesteps)
    atomic_write_json(run.path / CONFIG_JSON, config)
    print(f"resuming {run.path} to {int(timesteps)} steps (--timesteps; it was to stop at {own}); "
          "everything else as the run was configured")
    return int(timesteps)


def _resume_run(run_dir: str | os.PathLike, progress_bar: bool, eval_freq: int | None, eval_episodes: int | None,
                timesteps: int | None = None, fixed: Mapping[str, Any] | None = None,
                overrides: Mapping[str, Any] | Iterable[str] | None = None) -> Path:
    run = read_run(run_dir, require_model=False)
    check_resume_changes(run, fixed, overrides)
    # the run's own schedule unless the caller gives one (runs from before it was recorded: the old default)
    eval_freq = int(run.manifest.get("eval_freq", 5000)) if eval_freq is None else eval_freq
    eval_episodes = int(run.manifest.get("eval_episodes", 1)) if eval_episodes is None else eval_episodes
    # a run from before --eval-starts was recorded resumes as it began: nominal start only
    eval_starts = resolve_eval_starts(int(run.manifest.get("eval_starts", 0)), run.env, run.backend)
    if run.status == "complete":
        raise RunError(f"{run.path} is complete ({run.num_timesteps} steps); nothing to resume (fine-tune it instead)")
    if "parent" in run.manifest:
        raise RunError(
            f"{run.path} is an interrupted fine-tune; rerun `sb3-aen finetune` from its parent {run.manifest['parent']}"
        )
    _check_replaced_place(run)
    repairs = prepare_resume(run.path, run.kind)
    run = read_run(run.path)  # now with its checkpoint
    raw = run.config.get("hyperparams") or {}
    cfg = resolve_hyperparams(run.algo, ENVS[run.env], raw, source=run.config.get("hyperparams_file"))
    learner_cls = LEARNERS[run.kind]
    train_env = learner_cls.train_env_of(run, cfg)
    eval_env = learner_cls.make_env(run.env, run.backend, nominal_env_kwargs(run.env, cfg.env_kwargs))
    starts_env = _make_starts_env(learner_cls, run.env, run.backend, cfg.env_kwargs, eval_starts)
    learner = _load_learner(learner_cls, run, train_env, eval_env, replay_buffer=True)
    learner.set_random_seed(run.seed)  # the same interrupted checkpoint resumes to the same result
    if learner.in_warmup():
        # interrupted during the warm-up: the rest of it uses the same behaviour policy (it is never saved)
        learner.attach_warmup_policy(cfg, run.env)
    try:
        total = _apply_resume_timesteps(run, learner, timesteps)
    except ConfigError:
        learner.close()
        eval_env.close()
        raise
    remaining = total - learner.num_timesteps
    manifest = dict(run.manifest)
    manifest.update(status="running", resumed_from=learner.num_timesteps, timesteps=total)
    if repairs:
        manifest["repairs"] = [*manifest.get("repairs", []), *repairs]
    write_manifest(run.path, manifest)
    learner.set_tensorboard(run.path / TB_DIR)
    t0 = time.time() - float(run.manifest.get("wall_s", 0.0))
    callbacks, evaluator = _callbacks(run.path, learner.kind, eval_env, eval_freq, eval_episodes,
                                      snapshot_freq=int(run.manifest.get("snapshot_freq", 0)),
                                      starts_env=starts_env, eval_starts=eval_starts)
    evaluator.best = _best_on_disk(run.path)
    _run_stages(learner, run.path, manifest, [_Stage(remaining, callbacks)], eval_env, progress_bar)
    learner.save(run.path)
    for done in (REPLAY_BUFFER, CHECKPOINT_JSON):  # complete: no longer a resumable checkpoint
        (run.path / done).unlink(missing_ok=True)
    replaces = manifest.pop("replaces", None)
    _finish(run.path, manifest, learner, evaluator, t0)
    return _take_replaced_place(run.path, replaces) if replaces else run.path


def _check_replaced_place(run: RunInfo) -> None:
    """Before resuming an interrupted ``--overwrite``: the folder it will replace must still be a run (checked again
    at the end); refused now rather than after training, when the finished run would stay hidden in its partial."""
    replaces = run.manifest.get("replaces")
    target = Path(replaces) if replaces else None
    if target is None or not (target.exists() and any(target.iterdir())):
        return
    try:
        check_replaceable(target, "run", protect=[])
    except RunError as exc:
        raise RunError(f"{exc}; this interrupted --overwrite run is kept in {run.path} (move it, or the folder in its "
                       "way, before resuming)") from None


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
