"""Noise-free evaluation of checkpoints: episode rollouts with the task's measurements, and whole runs.

``evaluate_run(RUN)`` loads the run's checkpoint (a zip for ``td3``, a team folder for ``aen_td3``/``itd3``),
rebuilds its env from the run's config, checks that the spaces match, runs deterministic episodes and
returns (and writes) success rate, final/max pot height, max tilt, safety violations and the pot-height
trajectory of every episode (the paper's Figure 8).
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np

from sb3_aen.common.actor_average import use_online_actor
from sb3_aen.common.imports import import_object
from sb3_aen.envs.two_arm_lift.physics import PHYSICS
from sb3_aen.multiagent import Coordinator, make_view_specs
from sb3_aen.td3 import TD3
from sb3_aen.workflows.config import ConfigError, check_backend, check_delta, check_env, load_hyperparams
from sb3_aen.workflows.run_envs import make_parallel_env, make_single_env, set_delta_kwarg
from sb3_aen.workflows.holding_eval import EVAL_INIT_NOISE, NOISE_FREE
from sb3_aen.workflows.io import atomic_write_json, read_json, to_plain
from sb3_aen.workflows.episode_metrics import measure_episode
from sb3_aen.workflows.runs import EVALUATION_JSON, RunError, RunInfo, read_run
from sb3_aen.version import __version__

SUMMARY_KEYS = ("success", "return", "length", "final_height", "max_height", "max_tilt", "max_gripper_dist_dev", "safety_stop",
                "peak_handle_force", "mean_handle_force", "force_stop")


class SpaceMismatchError(ConfigError):
    """A checkpoint's observation/action spaces do not fit the env it is evaluated on."""


# -- rollouts ---------------------------------------------------------------------------------------------------
def rollout_single(model: Any, env: Any, deterministic: bool = True, seed: int | None = None) -> dict[str, Any]:
    """One episode of an SB3 model on a gymnasium env; returns the summary and per-step height/tilt
    (:func:`~sb3_aen.workflows.episode_metrics.measure_episode`)."""
    return measure_episode(model, env, deterministic=deterministic, seed=seed)


def rollout_team(team: Any, env: Any, deterministic: bool = True, seed: int | None = None) -> dict[str, Any]:
    """One episode of a team (a :class:`~sb3_aen.Coordinator`, or any ``joint_obs -> joint action`` callable
    with ``reset()``) on a PettingZoo env (:func:`~sb3_aen.workflows.episode_metrics.measure_episode`)."""
    return measure_episode(team, env, deterministic=deterministic, seed=seed)


def summarize(episodes: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Means over episodes (``success``, ``safety_stop`` and ``force_stop`` become rates) plus the episode count."""
    out: dict[str, Any] = {"episodes": len(episodes)}
    for key in SUMMARY_KEYS:
        values = [float(e[key]) for e in episodes if e.get(key) is not None]
        out[key] = float(np.mean(values)) if values else None
    out["successes"] = int(sum(1 for e in episodes if e.get("success")))
    out["safety_violations"] = int(sum(1 for e in episodes if e.get("safety_stop")))
    out["force_stops"] = int(sum(1 for e in episodes if e.get("force_stop")))
    return out


def evaluate_policy(
    policy: Any, env: Any, kind: str, n_episodes: int = 1, seed: int | None = 0, seeds: Sequence[int] | None = None
) -> dict[str, Any]:
    """Run ``n_episodes`` deterministic episodes (the first reset seeded with ``seed``), or one episode per
    seed of ``seeds`` (each reset seeded: on the two-arm lift with ``init_noise`` a seed is a start); returns
    ``summarize(...)`` plus ``"episode_records"``."""
    rollout = rollout_team if kind == "team" else rollout_single
    if seeds is not None:
        episodes = [rollout(policy, env, seed=int(s)) for s in seeds]
    else:
        if n_episodes < 1:
            raise ConfigError(f"episodes must be >= 1, got {n_episodes}")
        episodes = [rollout(policy, env, seed=seed if k == 0 else None) for k in range(n_episodes)]
    summary = summarize(episodes)
    summary["episode_records"] = episodes
    return summary


# -- loading checkpoints -------------------------------------------------------------------------------------------
def _space_text(space: Any) -> str:
    return f"Box{tuple(space.shape)}" if hasattr(space, "shape") else str(space)


def check_single_spaces(model: Any, env: Any, where: str) -> None:
    if model.observation_space.shape != env.observation_space.shape or model.action_space.shape != env.action_space.shape:
        raise SpaceMismatchError(
            f"{where}: the checkpoint observes {_space_text(model.observation_space)} and acts in "
            f"{_space_text(model.action_space)}, but the env gives {_space_text(env.observation_space)} / "
            f"{_space_text(env.action_space)} (check env_kwargs such as shared_features)"
        )


def load_single(path: str | os.PathLike, env: Any) -> Any:
    """Load a centralized ``td3`` zip for ``env``, refusing a checkpoint whose spaces do not fit."""
    path = Path(path)
    try:
        model = TD3.load(path, device="cpu")
    except (zipfile.BadZipFile, KeyError, ValueError, RuntimeError) as exc:
        raise RunError(f"{path}: cannot load the checkpoint ({type(exc).__name__}: {exc})") from None
    check_single_spaces(model, env, str(path))
    return model


def load_team(path: str | os.PathLike, env: Any) -> Any:
    """Load a team folder for ``env`` (``Coordinator.load``), with a one-line error for mismatching spaces."""
    try:
        return Coordinator.load(path, env=env, device="cpu", load_replay_buffers=False)
    except FileNotFoundError as exc:
        raise RunError(str(exc)) from None
    except ValueError as exc:
        if "does not match" in str(exc):
            raise SpaceMismatchError(_team_mismatch(path, env) or f"{path}: {' '.join(str(exc).split())}") from None
        raise RunError(f"{path}: {' '.join(str(exc).split())}") from None


def _team_mismatch(path: str | os.PathLike, env: Any) -> str | None:
    """A one-line account of which agent's spaces do not fit ``env`` (shapes only)."""
    try:
        manifest = Coordinator.read_manifest(path)
        specs = make_view_specs(env, include_shared=manifest.get("include_shared", True))
        for agent in manifest["agents"]:
            model = import_object(manifest["algorithms"][agent]).load(
                Path(path) / manifest["files"][agent]["model"], device="cpu"
            )
            spec = specs.get(agent)
            if spec is None:
                return f"{path}: the env has no agent {agent!r} (it has {list(specs)})"
            if (
                model.observation_space.shape != spec.observation_space.shape
                or model.action_space.shape != spec.action_space.shape
            ):
                return (
                    f"{path}: agent {agent!r}: the checkpoint observes {_space_text(model.observation_space)} and acts in "
                    f"{_space_text(model.action_space)}, but its view of the env gives "
                    f"{_space_text(spec.observation_space)} / "
                    f"{_space_text(spec.action_space)} (check env_kwargs such as shared_features)"
                )
    except Exception:  # the generic message is still right
        return None
    return None


def run_env_kwargs(
    run: RunInfo,
    backend: str | None = None,
    delta: float | None = None,
    env_overrides: Mapping[str, Any] | None = None,
    physics: str | None = None,
) -> tuple[str, dict[str, Any]]:
    """(backend, env kwargs) to evaluate ``run`` with, after optional overrides.

    The judge is noise-free: training-time start noise and domain randomization are off (``init_noise=0``,
    ``randomize=None``) unless ``env_overrides`` set them. On the robosuite backend the physics defaults to
    ``"reference"`` (the only one it runs), so a run trained on ``"fast"`` is judged there as it should be.
    """
    backend = check_backend(backend) if backend else run.backend
    judge: dict[str, Any] = {}
    if run.env == "two_arm_lift":
        judge = dict(NOISE_FREE)
        if physics is not None:
            judge["physics"] = check_physics(physics)
        elif backend == "robosuite":
            judge["physics"] = "reference"
    kwargs = {**run.env_kwargs, **judge, **dict(env_overrides or {})}
    if delta is not None:
        kwargs = set_delta_kwarg(run.env, kwargs, check_delta(delta))
    return backend, kwargs


ACTORS = ("average", "online")
"""Which actor a judge runs: the one the run hands out (its actor average where it keeps one), or the online one."""


def load_run_policy(run: RunInfo, env: Any, actor: str = "average") -> Any:
    """The run's trained policy (SB3 model or team coordinator) for ``env``.

    ``actor="online"``: models that keep a running average of their actor (``actor_average_rate``) act with the
    online actor instead, i.e. as the same run trained without the option would (its training is the same).
    """
    if actor not in ACTORS:
        raise ConfigError(f"actor must be one of {', '.join(ACTORS)}, got {actor!r}")
    policy = load_team(run.model_path, env) if run.kind == "team" else load_single(run.model_path, env)
    if actor == "online":
        for model in policy.models.values() if run.kind == "team" else [policy]:
            use_online_actor(model)
    return policy


def make_eval_env(run: RunInfo, backend: str, env_kwargs: Mapping[str, Any], render_mode: str | None = None) -> Any:
    extra = {"render_mode": render_mode} if render_mode else {}
    if run.kind == "team":
        return make_parallel_env(run.env, backend, env_kwargs, **extra)
    return make_single_env(run.env, backend, env_kwargs, **extra)


JUDGE_INIT_NOISE = EVAL_INIT_NOISE  # one scale for the judges and the periodic evaluation's starts
"""``init_noise`` of the perturbed starts ``evaluate --starts N`` judges on (the same for every run)."""


def check_physics(physics: str) -> str:
    if physics not in PHYSICS:
        raise ConfigError(f"unknown physics {physics!r}; choose one of {', '.join(PHYSICS)}")
    return physics


def _check_starts(run: RunInfo, starts: int, first_start: int) -> None:
    """``evaluate --starts N --first-start F``: refused up front unless the lift's bank holds starts F..F+N-1 once."""
    if int(starts) != starts or starts < 0:
        raise ConfigError(f"--starts must be an integer >= 0, got {starts!r}")
    if starts and run.env != "two_arm_lift":
        raise ConfigError(f"--starts needs the two_arm_lift env (the {run.env} env draws its own starts)")
    from sb3_aen.envs.two_arm_lift.starts import BANK_SIZE  # the env package: only for the lift's starts
    if int(first_start) != first_start or first_start < 0:
        raise ConfigError(f"--first-start must be an integer >= 0, got {first_start!r}")
    if first_start and not starts:
        raise ConfigError("--first-start needs --starts N (the number of perturbed starts to judge)")
    if first_start + starts > BANK_SIZE:  # start s is bank entry s % BANK_SIZE: more would judge some starts twice
        if not first_start:
            raise ConfigError(f"--starts {starts}: the bank holds {BANK_SIZE} perturbed starts; give at most {BANK_SIZE}")
        raise ConfigError(f"--starts {starts} from --first-start {first_start}: the bank holds {BANK_SIZE} perturbed "
                          f"starts (0-{BANK_SIZE - 1}); the last one judged would be {first_start + starts - 1}")


def _judge(episodes: int, seed: int | None, starts: int, first_start: int) -> dict[str, Any]:
    """What an evaluation record says of the evaluation that wrote it, besides its env (recorded beside it)."""
    return {"sb3_aen_version": __version__, "episodes": int(episodes), "seed": seed, "starts": int(starts),
            "first_start": int(first_start)}


_SAME_EVALUATION_KEYS = ("judge", "backend", "physics", "delta", "env_kwargs")


def _other_evaluation(existing: Any, planned: Mapping[str, Any]) -> str | None:
    """How the record ``existing`` differs from the evaluation about to be written (None: the same one, rerun)."""
    if not isinstance(existing, Mapping) or not isinstance(existing.get("judge"), Mapping):
        return "written without a judge record (by an older sb3_aen, or committed with a shipped run)"
    version = existing["judge"].get("sb3_aen_version")
    if version != __version__:
        return f"written by sb3_aen {version} (this is {__version__})"
    plain = to_plain(planned)
    differs = [k for k in _SAME_EVALUATION_KEYS if to_plain(existing.get(k)) != plain.get(k)]
    if differs:
        judge_keys = [k for k in plain["judge"] if to_plain(existing["judge"].get(k)) != plain["judge"][k]]
        return f"of other settings ({', '.join([*judge_keys, *(k for k in differs if k != 'judge')])})"
    return None


def check_evaluation_record(
    run_dir: str | os.PathLike,
    episodes: int = 1,
    backend: str | None = None,
    delta: float | None = None,
    env_overrides: Mapping[str, Any] | None = None,
    seed: int | None = 0,
    physics: str | None = None,
    starts: int = 0,
    first_start: int = 0,
    overwrite: bool = False,
) -> Path:
    """The record :func:`evaluate_run` writes into the run by default (``RUN/evaluation*.json``), refused
    (``ConfigError``, one line) when it exists and another evaluation wrote it (another sb3_aen version, other
    settings, a shipped run's committed judge record) unless ``overwrite``: rerunning the same evaluation replaces
    it, as ``evaluate --json FILE --overwrite`` replaces only an earlier evaluation. Called before anything runs."""
    run = read_run(run_dir)
    backend, kwargs = run_env_kwargs(run, backend, delta, env_overrides, physics)
    path = run.path / evaluation_filename(run, backend, delta, env_overrides, physics=physics, starts=starts,
                                          first_start=first_start)
    if overwrite or not path.exists():
        return path
    try:
        existing = read_json(path)
    except (OSError, ValueError):
        existing = None
    why = _other_evaluation(existing, {"judge": _judge(episodes, seed, starts, first_start), "backend": backend,
                                       "physics": _physics_of(run, kwargs), "delta": _delta_of(run, kwargs),
                                       "env_kwargs": kwargs})
    if why is not None:
        raise ConfigError(f"{path} holds an evaluation {why}; it is kept: pass --overwrite (overwrite=True) to "
                          "replace it, or --json FILE to write this one elsewhere")
    return path


def _physics_of(run: RunInfo, kwargs: Mapping[str, Any]) -> str | None:
    return kwargs.get("physics", "reference") if run.env == "two_arm_lift" else None


def _delta_of(run: RunInfo, kwargs: Mapping[str, Any]) -> float | None:
    return kwargs.get("delta", 0.02 if run.env == "two_arm_lift" else None)


def evaluate_run(
    run_dir: str | os.PathLike,
    episodes: int = 1,
    backend: str | None = None,
    delta: float | None = None,
    env_overrides: Mapping[str, Any] | None = None,
    seed: int | None = 0,
    out: str | os.PathLike | None = None,
    physics: str | None = None,
    starts: int = 0,
    first_start: int = 0,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Noise-free evaluation of a run folder's checkpoint; writes ``evaluation.json`` (or ``out``).

    :param run_dir: a run folder written by :func:`~sb3_aen.workflows.train_run` (or a finetune).
    :param episodes: deterministic episodes from the nominal start (the two-arm lift is deterministic: 1 is enough).
    :param backend: evaluate on another backend (e.g. ``"robosuite"``, the reference); default the run's.
    :param delta: evaluate under another safety limit (m); default the run's.
    :param env_overrides: more env kwargs.
    :param seed: seed of the first reset.
    :param out: where to write the JSON (default ``RUN/evaluation.json``, or ``RUN/evaluation_<backend>...json`` when
        evaluated on another backend, physics, delta, env kwargs or with starts; ``""`` writes nothing).
    :param physics: judge on this physics (``"reference"`` / ``"fast"``); default the run's (``"reference"`` on
        the robosuite backend).
    :param starts: also run one episode from each of the perturbed starts ``first_start .. first_start+starts-1``
        (``init_noise=``:data:`JUDGE_INIT_NOISE`, the same starts for every run), reported under ``"starts"``.
    :param first_start: the first of them (issue 36's fresh judge: 20, as 0-19 have steered earlier choices).
    :param overwrite: replace the default record even when another evaluation wrote it (another sb3_aen version,
        other settings, a shipped run's committed record); without it such a record is kept and the call refused
        before anything runs (:func:`check_evaluation_record`). The same evaluation rerun replaces its record.
    :return: the summary of the nominal start: ``success`` (rate), ``successes``, ``final_height``, ``max_height``,
        ``max_tilt``, ``safety_violations``, ..., ``episode_records`` with each episode's height trajectory; and with
        ``starts`` a ``"starts"`` entry with the same summary over the perturbed starts.
    """
    run = read_run(run_dir)
    if int(episodes) != episodes or episodes < 1:
        raise ConfigError(f"--episodes must be a positive integer, got {episodes!r}")
    _check_starts(run, starts, first_start)
    record = None
    if out is None:
        record = check_evaluation_record(run_dir, episodes, backend, delta, env_overrides, seed, physics, starts,
                                         first_start, overwrite)
    backend, kwargs = run_env_kwargs(run, backend, delta, env_overrides, physics)
    env = make_eval_env(run, backend, kwargs)
    try:
        policy = load_run_policy(run, env)
        result = evaluate_policy(policy, env, run.kind, int(episodes), seed=seed)
    finally:
        env.close()
    if starts:
        start_kwargs = {**kwargs, "init_noise": JUDGE_INIT_NOISE}
        if backend == "robosuite":
            raise ConfigError("--starts needs the mujoco backend (the robosuite backend replays the nominal start)")
        env = make_eval_env(run, backend, start_kwargs)
        try:
            policy = load_run_policy(run, env)
            result["starts"] = evaluate_policy(policy, env, run.kind,
                                               seeds=range(int(first_start), int(first_start) + int(starts)))
        finally:
            env.close()
    result.update(
        run=str(run.path),
        algo=run.algo,
        env=run.env,
        backend=backend,
        physics=_physics_of(run, kwargs),
        seed=run.seed,
        num_timesteps=run.num_timesteps,
        delta=_delta_of(run, kwargs),
        env_kwargs=kwargs,
        judge=_judge(episodes, seed, starts, first_start),  # which evaluation wrote the record (check_evaluation_record)
    )
    if out != "":
        atomic_write_json(Path(out) if out else cast(Path, record), result)  # out None: the record checked above
    return result


def evaluation_filename(
    run: RunInfo,
    backend: str,
    delta: float | None = None,
    env_overrides: Mapping[str, Any] | None = None,
    physics: str | None = None,
    starts: int = 0,
    first_start: int = 0,
) -> str:
    """``evaluation.json`` for the run's own env; ``evaluation_<backend>[_<physics>][_delta<d>][_starts<n>][_custom].json``
    otherwise, so that evaluating on another backend, physics, limit or set of starts never replaces the run's own
    evaluation (starts from ``first_start`` > 0: ``_starts<first>-<last>``)."""
    own_physics = run.env_kwargs.get("physics", "reference")
    other_physics = physics is not None and physics != own_physics
    if backend == run.backend and delta is None and not env_overrides and not other_physics and not starts:
        return EVALUATION_JSON
    parts = [backend] + ([cast(str, physics)] if other_physics else []) + ([f"delta{delta:g}"] if delta is not None else [])
    which = f"starts{first_start}-{first_start + starts - 1}" if first_start else f"starts{starts}"
    parts += ([which] if starts else []) + (["custom"] if env_overrides else [])
    return f"evaluation_{'_'.join(parts)}.json"


def evaluate_checkpoint(
    path: str | os.PathLike,
    episodes: int = 1,
    env: str = "two_arm_lift",
    backend: str = "mujoco",
    env_kwargs: Mapping[str, Any] | None = None,
    seed: int | None = 0,
) -> dict[str, Any]:
    """Evaluate a bare checkpoint: a centralized ``td3`` zip or a team folder (``manifest.json`` + zips), on the
    env built from ``env_kwargs`` (default: the hyperparameter file's ``env_kwargs``)."""
    path = Path(path)
    env = check_env(env)
    if not path.exists():
        raise RunError(f"{path} does not exist")
    is_team = path.is_dir() and (path / "manifest.json").is_file()
    if not is_team and not (path.is_file() and path.suffix == ".zip"):
        raise RunError(f"{path}: expected a run folder, a team folder (manifest.json) or a .zip checkpoint")
    algo = "aen_td3" if is_team else "td3"
    if env_kwargs is None:
        env_kwargs = load_hyperparams(algo, env).env_kwargs
    if is_team:
        penv = make_parallel_env(env, backend, env_kwargs)
        policy: Any = load_team(path, penv)
        result = evaluate_policy(policy, penv, "team", episodes, seed=seed)
        penv.close()
    else:
        _check_zip_is_single(path)
        senv = make_single_env(env, backend, env_kwargs)
        policy = load_single(path, senv)
        result = evaluate_policy(policy, senv, "single", episodes, seed=seed)
        senv.close()
    physics = dict(env_kwargs).get("physics", "reference") if env == "two_arm_lift" else None
    result.update(run=str(path), algo=algo, env=env, backend=backend, physics=physics, env_kwargs=dict(env_kwargs))
    return result


def _check_zip_is_single(path: Path) -> None:
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data"))
    except (zipfile.BadZipFile, KeyError, ValueError) as exc:
        raise RunError(f"{path}: not an SB3 checkpoint zip ({exc})") from None
    module = (data.get("policy_class") or {}).get("__module__", "")
    if module.startswith("sb3_aen.aen_td3"):
        raise RunError(f"{path} is one agent of a team (AENTD3); evaluate its team folder (with manifest.json) instead")


def _backend_label(row: Mapping[str, Any]) -> str:
    """The simulator an evaluation ran on: the lift's backend; the cooperative bar-lift is plain numpy whatever
    backend its run recorded (``backend`` only picks the two-arm lift's simulator)."""
    if row.get("env", "two_arm_lift") != "two_arm_lift":
        return "numpy"
    return str(row.get("backend", ""))


def format_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The evaluation table printed by ``sb3-aen evaluate``."""
    with_starts = any(r.get("starts") for r in rows)
    headers = ["run", "backend", "physics", "episodes", "success", "final height (m)", "max height (m)",
               "max tilt (deg)", "safety violations", "force stops", "peak handle force (N)"] + (
                   ["perturbed starts: success"] if with_starts else [])
    lines = []
    for r in rows:
        tilt = r.get("max_tilt")
        line = [
            str(r.get("run", "")),
            _backend_label(r),
            str(r.get("physics") or "-"),
            str(r.get("episodes", "")),
            _rate(r),
            _fmt(r.get("final_height")),
            _fmt(r.get("max_height")),
            "-" if tilt is None else f"{np.degrees(tilt):.2f}",
            f"{r.get('safety_violations', 0)}/{r.get('episodes', 0)}",
            f"{r.get('force_stops', 0)}/{r.get('episodes', 0)}",
            "-" if r.get("peak_handle_force") is None else f"{r['peak_handle_force']:.1f}",
        ]
        if with_starts:
            line.append(_rate(r["starts"]) if r.get("starts") else "-")
        lines.append(line)
    widths = [max(len(h), *(len(line[i]) for line in lines)) for i, h in enumerate(headers)]
    out = ["  ".join(h.ljust(w) for h, w in zip(headers, widths)), "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.ljust(w) for c, w in zip(line, widths)) for line in lines]
    return "\n".join(out)


def _rate(summary: Mapping[str, Any]) -> str:
    return f"{summary.get('successes', 0)}/{summary.get('episodes', 0)} ({100 * (summary.get('success') or 0):.0f}%)"


def _fmt(value: Any) -> str:
    return "-" if value is None else f"{float(value):.3f}"


def read_evaluation(run_dir: str | os.PathLike) -> dict[str, Any] | None:
    file = Path(run_dir) / EVALUATION_JSON
    return read_json(file) if file.is_file() else None
