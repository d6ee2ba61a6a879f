"""How robust is a trained lift? The noise-free policy under sensor noise, an action delay and a changed pot.

For each run folder (an AEN-TD3 / ITD3 team or a centralized TD3 model on the two-arm lift) the checkpoint is
judged, as ``sb3-aen evaluate`` does (deterministic actions, no training-time start noise or randomization, on
physics ``"reference"`` unless ``--physics`` says otherwise), from the nominal start under each condition:

- ``none``: no perturbation (the plain evaluation);
- ``noise<sigma>``: N(0, sigma) rad added to every joint angle the policy observes (sigma 0.002 / 0.005 / 0.01),
  not to the env's state; shared features (pot height, tilt, gap) are left alone; seeded per episode
  (``--noise-seed``), so a rerun sees the same noise;
- ``delay1``: one-step action delay: the action applied at step t is the one the policy chose at step t-1
  (zero velocity at step 0);
- ``mass0.7`` / ``mass1.3`` / ``friction0.7``: the pot's nominal mass / sliding friction scaled (the env's
  ``randomize`` with ``low == high``).

``--starts N`` also runs, for every condition, the perturbed starts ``0 .. N-1`` at ``init_noise=1.0`` (the
starts ``sb3-aen evaluate --starts`` judges on) and reports their success count. One markdown table per run is
printed (rows: conditions; columns: success, final pot height, max tilt, safety stop, and the starts' counts) and
with ``--out FILE`` written to a markdown file together with the exact command.

The perturbations are wrappers around the policy (:class:`JointNoise`, :class:`ActionDelay`) or env overrides;
episodes are run by :func:`sb3_aen.workflows.evaluation.rollout_team` / ``rollout_single``.

    python benchmarks/probe_robustness.py checkpoints/aen_td3 checkpoints/td3
    python benchmarks/probe_robustness.py checkpoints/aen_td3 checkpoints/td3 --starts 5 \\
        --out docs/results/robustness_shipped.md
    python benchmarks/probe_robustness.py checkpoints/td3 --conditions none delay1 --horizon 50
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from sb3_aen.common.files import atomic_write
from sb3_aen.envs.two_arm_lift.physics import PHYSICS
from sb3_aen.envs.two_arm_lift.task import AGENTS, ARM_JOINTS
from sb3_aen.workflows.config import BACKENDS, ConfigError
from sb3_aen.workflows.evaluation import (
    JUDGE_INIT_NOISE,
    load_run_policy,
    make_eval_env,
    rollout_single,
    rollout_team,
    run_env_kwargs,
    summarize,
)
from sb3_aen.workflows.runs import RunInfo, read_run

JOINTS_PER_ARM = len(ARM_JOINTS)
CENTRAL_JOINTS = len(AGENTS) * JOINTS_PER_ARM
"""Joint angles at the front of the centralized observation ``[left 6, right 6, shared features...]``."""


# -- policy wrappers -----------------------------------------------------------------------------------------------
def _zeros_like(action: Any) -> Any:
    if isinstance(action, Mapping):
        return {k: np.zeros_like(np.asarray(v)) for k, v in action.items()}
    return np.zeros_like(np.asarray(action))


def _copy(action: Any) -> Any:
    if isinstance(action, Mapping):
        return {k: np.array(v, copy=True) for k, v in action.items()}
    return np.array(action, copy=True)


class PolicyWrapper:
    """A policy seen through a perturbation; acts like the wrapped policy for the rollouts of
    :mod:`sb3_aen.workflows.evaluation`.

    :param policy: a team (:class:`~sb3_aen.Coordinator`: ``predict(joint_obs, deterministic, shared_obs)`` returns
        ``{agent: action}``) or an SB3 model on the centralized env (``predict(obs, deterministic)`` returns
        ``(action, state)``).
    :param kind: ``"team"`` or ``"single"``; default: ``"team"`` when ``policy`` has ``models``.

    Subclasses override :meth:`observe` (what the policy sees) and/or :meth:`act` (what the env gets), and
    :meth:`reset`, which must be called before every episode (``run_episodes`` does).
    Other attributes (``models``, ``uses_shared_features``, ``observation_space``...) are the wrapped policy's.
    """

    def __init__(self, policy: Any, kind: str | None = None) -> None:
        kind = kind or ("team" if hasattr(policy, "models") else "single")
        if kind not in ("team", "single"):
            raise ValueError(f"kind must be 'team' or 'single', got {kind!r}")
        self.policy = policy
        self.kind = kind

    def __getattr__(self, name: str) -> Any:  # only for attributes this wrapper does not define
        if name == "policy":
            raise AttributeError(name)
        return getattr(self.policy, name)

    def reset(self, seed: int | None = None) -> None:
        """Start an episode (``seed``: the episode's reset seed)."""
        if isinstance(self.policy, PolicyWrapper):
            self.policy.reset(seed)

    def observe(self, obs: Any) -> Any:
        return obs

    def act(self, action: Any) -> Any:
        return action

    def predict(self, obs: Any, deterministic: bool = True, shared_obs: np.ndarray | None = None, **kwargs: Any) -> Any:
        seen = self.observe(obs)
        if self.kind == "team":
            return self.act(self.policy.predict(seen, deterministic=deterministic, shared_obs=shared_obs))
        action, state = self.policy.predict(seen, deterministic=deterministic, **kwargs)
        return self.act(action), state


class JointNoise(PolicyWrapper):
    """Adds N(0, ``sigma``) (rad) to every joint angle the policy observes; the env's state, and the shared
    features (passed separately to a team; after the 12 joint angles of a centralized observation), are untouched.

    The noise is reproducible: :meth:`reset` with an episode seed ``s`` restarts the draws from
    ``numpy.random.default_rng([seed, s])`` (without one, from ``default_rng(seed)``).
    """

    def __init__(self, policy: Any, sigma: float, seed: int = 0, kind: str | None = None) -> None:
        super().__init__(policy, kind)
        sigma = float(sigma)
        if not (np.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"sigma must be a finite number >= 0 (rad), got {sigma!r}")
        if int(seed) != seed or seed < 0:
            raise ValueError(f"the noise seed must be an integer >= 0, got {seed!r}")
        self.sigma = sigma
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.rng = np.random.default_rng(self.seed if seed is None else [self.seed, int(seed)])

    def _noisy(self, angles: Any) -> np.ndarray:
        angles = np.asarray(angles)
        return (angles + self.rng.normal(0.0, self.sigma, size=angles.shape)).astype(angles.dtype)

    def observe(self, obs: Any) -> Any:
        if self.kind == "team":  # {agent: its 6 joint angles}
            return {agent: self._noisy(o) for agent, o in obs.items()}
        obs = np.array(obs, copy=True)
        obs[..., :CENTRAL_JOINTS] = self._noisy(obs[..., :CENTRAL_JOINTS])
        return obs


class ActionDelay(PolicyWrapper):
    """The env gets the action the policy chose ``steps`` control steps earlier (zero velocity before that)."""

    def __init__(self, policy: Any, steps: int = 1, kind: str | None = None) -> None:
        super().__init__(policy, kind)
        if int(steps) != steps or steps < 1:
            raise ValueError(f"the delay must be a whole number of steps >= 1, got {steps!r}")
        self.steps = int(steps)
        self._queue: deque = deque()

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._queue = deque()

    def act(self, action: Any) -> Any:
        if not self._queue:
            self._queue.extend(_zeros_like(action) for _ in range(self.steps))
        self._queue.append(_copy(action))
        return self._queue.popleft()


# -- conditions ----------------------------------------------------------------------------------------------------
class Condition(NamedTuple):
    """A row of the table: a policy wrapper and/or env overrides.

    :param name: short name (``--conditions``).
    :param label: the row's text.
    :param wrap: ``(policy, kind, noise_seed) -> wrapped policy``; ``None``: the policy as it is.
    :param env_overrides: env kwargs on top of the judge's (e.g. ``randomize``); ``None``: none.
    """

    name: str
    label: str
    wrap: Callable[[Any, str, int], Any] | None = None
    env_overrides: Mapping[str, Any] | None = None


def _noise(sigma: float) -> Condition:
    return Condition(f"noise{sigma:g}", f"joint-reading noise sigma={sigma:g} rad",
                     lambda p, kind, seed: JointNoise(p, sigma, seed=seed, kind=kind))


def _pot(key: str, scale: float) -> Condition:
    return Condition(f"{key}{scale:g}", f"pot {key} x{scale:g}", env_overrides={"randomize": {key: (scale, scale)}})


CONDITIONS: tuple[Condition, ...] = (
    Condition("none", "none"),
    _noise(0.002),
    _noise(0.005),
    _noise(0.01),
    Condition("delay1", "action delay 1 step", lambda p, kind, seed: ActionDelay(p, 1, kind=kind)),
    _pot("mass", 0.7),
    _pot("mass", 1.3),
    _pot("friction", 0.7),
)
CONDITION_NAMES = tuple(c.name for c in CONDITIONS)


# -- running -------------------------------------------------------------------------------------------------------
def run_episodes(policy: Any, env: Any, kind: str, seeds: Iterable[int]) -> dict[str, Any]:
    """One deterministic episode per reset seed (``policy.reset(seed)`` first where it has one); ``summarize``
    plus ``"episode_records"``."""
    rollout = rollout_team if kind == "team" else rollout_single
    episodes = []
    for s in seeds:
        if isinstance(policy, PolicyWrapper):
            policy.reset(int(s))
        episodes.append(rollout(policy, env, seed=int(s)))
    summary = summarize(episodes)
    summary["episode_records"] = episodes
    return summary


def _evaluate(run: RunInfo, backend: str, kwargs: Mapping[str, Any], cond: Condition, seeds: Sequence[int],
              noise_seed: int, actor: str = "average") -> dict[str, Any]:
    """``cond`` on a fresh env (and policy) for ``kwargs``, so that a condition's result does not depend on which
    conditions ran before it (a reused env is not history-free: on td3's delayed starts one failing start's safety
    stop came and went with the env's earlier episodes)."""
    env = make_eval_env(run, backend, kwargs)
    try:
        policy = load_run_policy(run, env, actor)
        if cond.wrap is not None:
            policy = cond.wrap(policy, run.kind, noise_seed)
        return run_episodes(policy, env, run.kind, seeds)
    finally:
        env.close()


def probe_run(run_dir: str, conditions: Sequence[Condition] = CONDITIONS, physics: str = "reference",
              backend: str | None = None, starts: int = 0, horizon: int | None = None,
              noise_seed: int = 0) -> dict[str, Any]:
    """Every condition on one run folder: ``{"run", "algo", "kind", "backend", "physics", "rows": [...]}``, each
    row with the condition, the nominal start's summary and (with ``starts``) the perturbed starts' summary."""
    run = read_run(run_dir)
    check_run(run, backend, starts)
    used_backend, _ = run_env_kwargs(run, backend, physics=physics)
    rows = []
    for cond in conditions:
        overrides = {**({"horizon": int(horizon)} if horizon else {}), **(cond.env_overrides or {})}
        _, kwargs = run_env_kwargs(run, backend, env_overrides=overrides, physics=physics)
        row: dict[str, Any] = {"condition": cond.name, "label": cond.label, "env_kwargs": kwargs}
        row["nominal"] = _evaluate(run, used_backend, kwargs, cond, [0], noise_seed)
        if starts:
            start_kwargs = {**kwargs, "init_noise": JUDGE_INIT_NOISE}
            row["starts"] = _evaluate(run, used_backend, start_kwargs, cond, range(int(starts)), noise_seed)
        rows.append(row)
    return {"run": str(run_dir), "algo": run.algo, "kind": run.kind, "backend": used_backend, "physics": physics,
            "starts": int(starts), "rows": rows}


def check_run(run: RunInfo, backend: str | None, starts: int) -> None:
    if run.env != "two_arm_lift":
        raise ConfigError(f"{run.path}: a {run.env} run; this probe needs a two_arm_lift run (12 joint angles)")
    if starts and (backend or run.backend) == "robosuite":
        raise ConfigError("--starts needs the mujoco backend (the robosuite backend replays the nominal start)")


# -- tables --------------------------------------------------------------------------------------------------------
def _yes(value: Any) -> str:
    return "-" if value is None else ("yes" if value else "no")


def format_table(result: Mapping[str, Any]) -> str:
    """The markdown table of one run's :func:`probe_run` result."""
    starts = result.get("starts", 0)
    headers = ["condition", "success", "final pot height (m)", "max tilt (deg)", "safety stop"]
    if starts:
        headers += [f"starts 0-{starts - 1}: success", "starts: safety stops"]
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    for row in result["rows"]:
        ep = row["nominal"]["episode_records"][0]
        height = ep.get("final_height")
        cells = [row["label"], _yes(ep.get("success")), "-" if height is None else f"{height:.3f}",
                 f"{np.degrees(ep['max_tilt']):.1f}", _yes(ep.get("safety_stop"))]
        if starts:
            s = row["starts"]
            cells += [f"{s['successes']}/{s['episodes']}", f"{s['safety_violations']}/{s['episodes']}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def format_heading(result: Mapping[str, Any]) -> str:
    starts = result.get("starts", 0)
    where = f"backend {result['backend']}, physics {result['physics']}"
    extra = f"; starts 0-{starts - 1} at init_noise={JUDGE_INIT_NOISE:g}" if starts else ""
    return f"## {result['run']} ({result['algo']}, {result['kind']}; {where}{extra})"


def write_markdown(path: str | Path, command: str, results: Sequence[Mapping[str, Any]], seconds: float,
                   noise_seed: int) -> None:
    parts = [
        "# Robustness probe of trained checkpoints",
        "",
        "Written by `benchmarks/probe_robustness.py`:",
        "",
        "```bash",
        command,
        "```",
        "",
        "Deterministic policy; the nominal start (one episode) is success / final height / max tilt / safety stop; "
        "`starts` columns count the perturbed starts. Joint-reading noise is added to the policy's observed joint "
        f"angles only (noise seed {noise_seed}); the action delay applies the previous step's action (zero at step "
        "0); pot mass / friction are scaled through the env's `randomize` with low == high.",
        "",
    ]
    for result in results:
        parts += [format_heading(result), "", format_table(result), ""]
    parts += [f"Wall time: {seconds:.0f} s.", ""]
    atomic_write(path, "\n".join(parts))


# -- command line --------------------------------------------------------------------------------------------------
def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="probe_robustness.py",
        description="Success of trained two-arm-lift checkpoints under joint-reading noise, an action delay and a "
        "changed pot.",
    )
    parser.add_argument("runs", nargs="+", metavar="RUN", help="run folders (sb3-aen train / share)")
    parser.add_argument("--physics", default="reference", choices=list(PHYSICS), help="physics to judge on")
    parser.add_argument("--backend", default=None, choices=list(BACKENDS), help="backend (default: the run's)")
    parser.add_argument("--starts", type=_count, default=0, metavar="N",
                        help=f"also run perturbed starts 0..N-1 (init_noise={JUDGE_INIT_NOISE:g}) per condition")
    parser.add_argument("--horizon", type=_positive_int, default=None, help="episode length (default: the run's)")
    parser.add_argument("--conditions", nargs="+", default=list(CONDITION_NAMES), choices=list(CONDITION_NAMES),
                        metavar="NAME", help=f"conditions to run (default all: {' '.join(CONDITION_NAMES)})")
    parser.add_argument("--noise-seed", type=_count, default=0, help="seed of the joint-reading noise")
    parser.add_argument("--out", default=None, metavar="FILE", help="also write the tables to this markdown file")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    script = sys.argv[0] if argv is None else "benchmarks/probe_robustness.py"
    argv = list(sys.argv[1:] if argv is None else argv)
    command = " ".join(shlex.quote(a) for a in ["python", script, *argv])
    conditions = [c for c in CONDITIONS if c.name in args.conditions]
    try:
        for run_dir in args.runs:  # refuse a bad folder before running anything
            check_run(read_run(run_dir), args.backend, args.starts)
        t0 = time.perf_counter()
        results = []
        for run_dir in args.runs:
            t_run = time.perf_counter()
            result = probe_run(run_dir, conditions, physics=args.physics, backend=args.backend, starts=args.starts,
                               horizon=args.horizon, noise_seed=args.noise_seed)
            results.append(result)
            print(format_heading(result), "", format_table(result), "", sep="\n")
            print(f"({time.perf_counter() - t_run:.0f} s)\n", flush=True)
        seconds = time.perf_counter() - t0
    except (ConfigError, ValueError) as exc:
        print(f"probe_robustness.py: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    if args.out:
        write_markdown(args.out, command, results, seconds, args.noise_seed)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
