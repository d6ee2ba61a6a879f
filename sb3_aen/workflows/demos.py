"""``sb3-aen record`` and ``train --demos``: demonstrations as an input of the workflows.

A producer is named on the command line: ``scripted`` (the two-arm lift's scripted reference lift, the
producer behind ``warmup_policy: scripted``), a run folder or ``pretrained:NAME`` (a trained team or centralized
model, acting deterministically). From Python any ``{agent: obs} -> {agent: action}`` callable records with
:func:`sb3_aen.multiagent.demonstrations.record_demonstrations` (a teleop device, a controller).

The env a dataset is recorded on is the preset's training env (``--algo``'s ``env_kwargs``, ``--set``
overrides) or, for a run, the run's; its settings go into the dataset, and a team trained on an env whose
spaces differ refuses it (:meth:`~sb3_aen.multiagent.demonstrations.Demonstrations.check_env`).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from sb3_aen.multiagent.demonstrations import (
    Demonstrations,
    add_to_model,
    describe,
    load_demonstrations,
    record_demonstrations,
)
from sb3_aen.workflows.config import ConfigError, ResolvedConfig, apply_overrides, load_hyperparams, parse_overrides
from sb3_aen.workflows.run_envs import make_parallel_env

SCRIPTED = "scripted"


def demonstrations_of(cfg: ResolvedConfig) -> Demonstrations | None:
    """The config's ``demos`` (and ``demo_episodes``), read and trimmed; ``None`` without them."""
    if not cfg.demos:
        return None
    try:
        return load_demonstrations(cfg.demos, episodes=cfg.demo_episodes)
    except (FileNotFoundError, ValueError) as exc:
        raise ConfigError(f"demos={cfg.demos}: {exc}") from None


def add_to_single_model(model: Any, demos: Demonstrations, env: str, backend: str, env_kwargs: Mapping[str, Any]) -> int:
    """Pre-fill a centralized model (its joint view is rebuilt from a fresh env of the same settings)."""
    penv = make_parallel_env(env, backend, env_kwargs)
    try:
        return add_to_model(model, penv, demos)
    finally:
        penv.close()


def _producer(policy: str, run: Any, penv: Any, env: str) -> tuple[Any, str]:
    """(callable or team, description) for ``--policy`` (``run``: its run folder, read; ``None`` for scripted)."""
    if run is None:
        if env != "two_arm_lift":
            raise ConfigError(f"--policy scripted exists for the two_arm_lift env only, not {env!r}")
        from sb3_aen.envs.two_arm_lift.scripted import ScriptedLift  # heavy: IK helpers on the MuJoCo model

        return ScriptedLift(penv.model), "the scripted reference lift (sb3_aen.envs.two_arm_lift.ScriptedLift)"
    if run.kind != "team":
        raise ConfigError(f"{policy} is a centralized ({run.algo}) run; record from a team run or --policy scripted")
    from sb3_aen.workflows.evaluation import load_run_policy  # heavy: loading a run builds its torch models

    what = f"the team of {run.path} ({run.algo}, seed {run.seed}, {run.num_timesteps} steps), deterministic"
    return load_run_policy(run, penv), what


def record_command(
    out: str | os.PathLike,
    policy: str,
    episodes: int,
    seed: int = 0,
    noise_std: float | None = None,
    algo: str = "aen_td3",
    env: str = "two_arm_lift",
    backend: str = "mujoco",
    overrides: Iterable[str] = (),
    overwrite: bool = False,
    progress_bar: bool = True,
) -> Path:
    """Record ``episodes`` episodes of ``policy`` on the training env of ``algo``'s preset and write a dataset."""
    if policy not in (SCRIPTED,) and not Path(policy).is_dir():
        raise ConfigError(f"--policy {policy!r}: give 'scripted', a run folder or pretrained:NAME")
    out = Path(out)
    if out.exists() and not overwrite:
        raise ConfigError(f"{out} exists: choose another folder or pass --overwrite")
    run = None
    if policy != SCRIPTED:
        from sb3_aen.workflows.runs import read_run  # heavy: the run module reads checkpoints' manifests

        run = read_run(policy)
        env, backend = run.env, run.backend
        # the run's own env settings, with only what --set says on top (not the preset's)
        own = {"env_kwargs": dict(run.config.get("env_kwargs") or {})}
        env_kwargs = apply_overrides(own, parse_overrides(overrides))["env_kwargs"]
    else:
        env_kwargs = load_hyperparams(algo, env, overrides=list(overrides)).env_kwargs
    penv = make_parallel_env(env, backend, env_kwargs)
    try:
        producer, what = _producer(policy, run, penv, env)
        bar = _progress(episodes) if progress_bar else None
        demos = record_demonstrations(
            penv, producer, episodes, seed=seed, noise_std=noise_std, progress=bar,
            meta={"env": env, "backend": backend, "env_kwargs": env_kwargs, "producer": what, "seed": seed,
                  "noise_std": noise_std},
        )
    finally:
        penv.close()
    path = demos.save(out, overwrite=overwrite)
    print(f"{path}: {describe(demos)}")
    return path


def _progress(total: int) -> Any:
    try:
        from tqdm import tqdm  # heavy: only for a terminal's progress bar
    except ImportError:  # pragma: no cover - tqdm comes with SB3's extras
        return None
    bar = tqdm(total=total, unit="episode", desc="recording", file=sys.stderr, disable=not sys.stderr.isatty())

    def update(done: int, _total: int) -> None:
        bar.update(done - bar.n)
        if done == _total:
            bar.close()

    return update
