"""Same seed, same result: fingerprints of short deterministic trainings, to check a refactor changed nothing.

A refactor of the learners, the coordinator or the views must leave training bit-identical. This script runs
a few short seeded trainings and hashes everything they produce: every parameter and optimizer tensor
(``model.get_parameters()``), every array of every replay buffer (AENTD3's stored a^o included), the logged
values (``progress.csv`` without its wall-clock columns, so ``aen/mse_vs_true`` is covered), the spaces of
the views, the predictions of the trained policy, and the team checkpoint (manifest without ``saved_at`` /
``versions``; the reloaded team's predictions). Record before the change, compare after::

    python benchmarks/check_same_result.py --write /tmp/before.json
    # ... refactor ...
    python benchmarks/check_same_result.py --compare /tmp/before.json    # exit status 1 on any difference

Cases (about a minute on one core, the lift's scene compilation included): AEN-TD3, ITD3 and AEN-SAC teams
and the centralized TD3 on the cooperative env (``CentralizedEnv``), as SB3's class and as ``sb3_aen.TD3``
(with its defaults, whose fingerprints must equal SB3's, and with the lift preset's exploration options); an
AEN-TD3 team and the centralized TD3
(``sb3_aen/TwoArmLift-v0``) on the two-arm lift with ``physics="fast"`` and shared features; the studies' team
(the committed AEN-TD3 preset, local actors, perturbed starts, a shortened warm-up); the rl-zoo3
team facade (``AENTeam``) on ``sb3_aen/CooperativeLift-v0``; predictions of the shipped team checkpoint
``checkpoints/aen_td3/team``. ``--cases`` picks some. Optimizer flags that only pick an implementation
(``foreach``) are not hashed. A fingerprint depends on the installed versions of
torch / numpy / SB3 and on the CPU, so compare runs made on the same machine and environment.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "osmesa")

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.logger import configure

ROOT = Path(__file__).resolve().parents[1]
TEAM_CHECKPOINT = ROOT / "checkpoints" / "aen_td3" / "team"
STEPS = 300
SMALL = dict(learning_starts=100, batch_size=64, buffer_size=1000, policy_kwargs=dict(net_arch=[32, 32]))
# progress.csv columns that measure wall-clock time, not the result
_CLOCK = ("time/fps", "time/time_elapsed")


# -- hashing -----------------------------------------------------------------------------------------------------
def _digest(obj: Any, h: Any) -> None:
    """Feed ``obj`` (nested dicts / lists / arrays / tensors / scalars) into ``h`` with its types and shapes."""
    if isinstance(obj, th.Tensor):
        obj = obj.detach().cpu().numpy()
    if isinstance(obj, np.ndarray):
        h.update(f"nd{obj.dtype.str}{obj.shape}".encode())
        h.update(np.ascontiguousarray(obj).tobytes())
    elif isinstance(obj, dict):
        h.update(b"{")
        for key in sorted(obj, key=str):
            h.update(repr(key).encode())
            _digest(obj[key], h)
        h.update(b"}")
    elif isinstance(obj, (list, tuple)):
        h.update(b"[")
        for item in obj:
            _digest(item, h)
        h.update(b"]")
    elif isinstance(obj, spaces.Box):
        _digest({"low": obj.low, "high": obj.high, "dtype": str(obj.dtype), "shape": obj.shape}, h)
    else:
        h.update(f"{type(obj).__name__}:{obj!r}".encode())


def fingerprint(obj: Any) -> str:
    h = hashlib.sha256()
    _digest(obj, h)
    return h.hexdigest()[:16]


def _buffer_arrays(buffer: Any) -> dict[str, Any]:
    out: dict[str, Any] = {k: v for k, v in vars(buffer).items() if isinstance(v, np.ndarray)}
    out["pos"], out["full"] = int(buffer.pos), bool(buffer.full)
    return out


def _progress(folder: Path) -> list[dict[str, str]]:
    file = folder / "progress.csv"
    if not file.is_file():
        return []
    with open(file) as f:
        return [{k: v for k, v in row.items() if k not in _CLOCK} for row in csv.DictReader(f)]


# Optimizer settings that pick an implementation, not a result: torch's foreach Adam does the per-tensor
# arithmetic of the for-loop one (sb3_aen.common.fast_update turns it on), so only what they compute is hashed.
_IMPLEMENTATION_SWITCHES = ("foreach",)


def _parameters(model: Any) -> dict[str, Any]:
    """``model.get_parameters()`` (weights and optimizer states) without the implementation switches."""
    params = model.get_parameters()
    for name, value in params.items():
        if isinstance(value, dict) and "param_groups" in value:
            groups = [{k: v for k, v in g.items() if k not in _IMPLEMENTATION_SWITCHES} for g in value["param_groups"]]
            params[name] = {**value, "param_groups": groups}
    return params


def _model_parts(model: Any, log_dir: Path) -> dict[str, str]:
    return {
        "parameters": fingerprint(_parameters(model)),
        "replay_buffer": fingerprint(_buffer_arrays(model.replay_buffer)),
        "logged": fingerprint(_progress(log_dir)),
        "spaces": fingerprint([model.observation_space, model.action_space]),
        "num_timesteps": str(model.num_timesteps),
    }


# -- cases -----------------------------------------------------------------------------------------------------------
def _team_case(make_env: Callable[[], Any], algo: str, tmp: Path, **kwargs: Any) -> dict[str, str]:
    from sb3_aen.multiagent import Coordinator, make_team

    env = make_env()
    team = make_team(env, algo, seed=0, **kwargs)
    for agent, model in team.models.items():
        model.set_logger(configure(str(tmp / f"log_{agent}"), ["csv"]))
    team.learn(STEPS, log_interval=1)
    out: dict[str, str] = {}
    for agent, model in team.models.items():
        out.update({f"{agent}/{k}": v for k, v in _model_parts(model, tmp / f"log_{agent}").items()})
    probe_env = make_env()
    obs, _ = probe_env.reset(seed=7)
    shared = None
    if getattr(probe_env, "shared_observation_space", None) is not None:
        shared = np.asarray(probe_env.shared_observation(), dtype=np.float32)
    out["predict"] = fingerprint(team.predict(obs, shared_obs=shared))
    out["views"] = fingerprint({a: [s.observation_space, s.action_space, s.partner_action_space, s.layout.to_dict()]
                                for a, s in team.specs.items()})
    path = team.save(tmp / "team", include_replay_buffers=True)
    manifest = json.loads((path / "manifest.json").read_text())
    # The members' zip digests are left out: SB3 writes the reprs of the policy and buffer classes' functions,
    # memory addresses included, into each zip's "data", so a digest moves whenever the package's import graph
    # changes (a new module) with the weights unchanged; the weights, buffers and predictions are hashed above.
    manifest = {k: v for k, v in manifest.items() if k not in ("saved_at", "versions")}
    manifest["files"] = {agent: {k: v for k, v in entry.items() if k != "sha256"}
                         for agent, entry in manifest.get("files", {}).items()}
    out["manifest"] = fingerprint(manifest)
    loaded = Coordinator.load(path, env=make_env())
    out["reloaded_predict"] = fingerprint(loaded.predict(obs, shared_obs=shared))
    out["reloaded_buffers"] = fingerprint({a: _buffer_arrays(m.replay_buffer) for a, m in loaded.models.items()})
    return out


def _single_case(make_env: Callable[[], Any], tmp: Path, algo: str = "stable_baselines3:TD3", **kwargs: Any) -> dict[str, str]:
    import importlib

    module, _, name = algo.partition(":")
    env = make_env()
    model = getattr(importlib.import_module(module), name)("MlpPolicy", env, seed=0, **kwargs)
    model.set_logger(configure(str(tmp / "log"), ["csv"]))
    model.learn(STEPS, log_interval=1)
    out = _model_parts(model, tmp / "log")
    probe = make_env()
    obs, _ = probe.reset(seed=7)
    out["reset_obs"] = fingerprint(obs)
    out["step"] = fingerprint(probe.step(probe.action_space.high * 0.5))
    out["predict"] = fingerprint(model.predict(obs, deterministic=True)[0])
    return out


def case_coop_aentd3(tmp: Path) -> dict[str, str]:
    from sb3_aen.envs.cooperative import parallel_env

    return _team_case(lambda: parallel_env(n_agents=2), "AENTD3", tmp, **SMALL)


def case_coop_itd3(tmp: Path) -> dict[str, str]:
    from sb3_aen.envs.cooperative import parallel_env

    return _team_case(lambda: parallel_env(n_agents=3), "ITD3", tmp, **SMALL)


def case_coop_aensac(tmp: Path) -> dict[str, str]:
    from sb3_aen.envs.cooperative import parallel_env

    return _team_case(lambda: parallel_env(n_agents=2), "AENSAC", tmp, **SMALL)


def case_coop_aensac_bc(tmp: Path) -> dict[str, str]:
    from sb3_aen.envs.cooperative import parallel_env

    return _team_case(lambda: parallel_env(n_agents=2), "AENSAC", tmp, actor_bc_weight=2.5, **SMALL)


def case_coop_aentqc(tmp: Path) -> dict[str, str]:
    from sb3_aen.envs.cooperative import parallel_env

    return _team_case(lambda: parallel_env(n_agents=2), "AENTQC", tmp, **SMALL)


def case_coop_aencrossq(tmp: Path) -> dict[str, str]:
    from sb3_aen.envs.cooperative import parallel_env

    return _team_case(lambda: parallel_env(n_agents=2), "AENCrossQ", tmp, **SMALL)


def case_coop_centralized_td3(tmp: Path) -> dict[str, str]:
    from sb3_aen.envs.cooperative import parallel_env
    from sb3_aen.multiagent import CentralizedEnv

    return _single_case(lambda: CentralizedEnv(parallel_env(n_agents=2)), tmp, **SMALL)


def case_coop_sb3aen_td3(tmp: Path) -> dict[str, str]:
    """sb3_aen.TD3 with its defaults: the same fingerprints as SB3's TD3 (coop_centralized_td3)."""
    from sb3_aen.envs.cooperative import parallel_env
    from sb3_aen.multiagent import CentralizedEnv

    return _single_case(lambda: CentralizedEnv(parallel_env(n_agents=2)), tmp, "sb3_aen:TD3", **SMALL)


def case_coop_sb3aen_td3_bc(tmp: Path) -> dict[str, str]:
    """sb3_aen.TD3 with the exploration options (the lift preset's: BC term, Gaussian warm-up, small actor init)."""
    from sb3_aen.envs.cooperative import parallel_env
    from sb3_aen.multiagent import CentralizedEnv

    return _single_case(lambda: CentralizedEnv(parallel_env(n_agents=2)), tmp, "sb3_aen:TD3", actor_bc_weight=0.4,
                        warmup_action_std=0.1, actor_init_scale=0.01, **SMALL)


_LIFT = dict(physics="fast", shared_features="height,tilt,gap")


def case_lift_aentd3(tmp: Path) -> dict[str, str]:
    from sb3_aen.envs.two_arm_lift import parallel_env

    return _team_case(lambda: parallel_env(**_LIFT), "AENTD3", tmp, **SMALL)


def case_lift_study_preset(tmp: Path) -> dict[str, str]:
    """The studies' team: the committed AEN-TD3 lift preset (local actors, scripted warm-up, BC term, [128, 128])
    on the fast physics with perturbed starts, its warm-up shortened to 100 steps: 300 steps, 200 gradient steps."""
    from sb3_aen.multiagent import Coordinator
    from sb3_aen.workflows.training import build_model, resolve_run_config

    cfg = resolve_run_config("aen_td3", "two_arm_lift", overrides={"learning_starts": 100, "actor_view": "local"},
                             env_kwargs={"physics": "fast", "init_noise": 1.0})
    team, penv = build_model(cfg, "two_arm_lift", "mujoco", 0)
    assert isinstance(team, Coordinator)
    team.learn(STEPS)
    out: dict[str, str] = {}
    for agent, model in team.models.items():
        out[f"{agent}/parameters"] = fingerprint(_parameters(model))
        out[f"{agent}/replay_buffer"] = fingerprint(_buffer_arrays(model.replay_buffer))
    obs, _ = penv.reset(seed=5)
    out["predict"] = fingerprint(team.predict(obs))
    return out


def case_lift_centralized_td3(tmp: Path) -> dict[str, str]:
    import gymnasium as gym

    return _single_case(lambda: gym.make("sb3_aen/TwoArmLift-v0", **_LIFT), tmp, **SMALL)


def case_zoo_team(tmp: Path) -> dict[str, str]:
    import gymnasium as gym

    from sb3_aen.zoo import COOPERATIVE_LIFT_ID, AENTeam

    team = AENTeam("MlpPolicy", COOPERATIVE_LIFT_ID, seed=0, **SMALL)
    team.learn(STEPS)
    out: dict[str, str] = {"structure": fingerprint(team.structure.to_dict()),
                           "spaces": fingerprint([team.observation_space, team.action_space])}
    for agent, model in team.models.items():
        out[f"{agent}/parameters"] = fingerprint(_parameters(model))
        out[f"{agent}/replay_buffer"] = fingerprint(_buffer_arrays(model.replay_buffer))
    env = gym.make(COOPERATIVE_LIFT_ID)
    obs, _ = env.reset(seed=7)
    out["predict"] = fingerprint(team.predict(np.stack([obs, obs * 0.5]), deterministic=True)[0])
    return out


def case_shipped_checkpoint(tmp: Path) -> dict[str, str]:
    from sb3_aen.multiagent import Coordinator

    if not (TEAM_CHECKPOINT / "manifest.json").is_file():
        return {"missing": str(TEAM_CHECKPOINT)}
    team = Coordinator.load(TEAM_CHECKPOINT, device="cpu", load_replay_buffers=False)
    obs, _ = team.env.reset(seed=3)
    out = {"predict": fingerprint(team.predict(obs)), "num_timesteps": str(team.num_timesteps)}
    out.update({f"{a}/parameters": fingerprint(_parameters(m)) for a, m in team.models.items()})
    return out


CASES: dict[str, Callable[[Path], dict[str, str]]] = {
    "coop_aentd3": case_coop_aentd3,
    "coop_itd3": case_coop_itd3,
    "coop_aensac": case_coop_aensac,
    "coop_aensac_bc": case_coop_aensac_bc,
    "coop_aentqc": case_coop_aentqc,
    "coop_aencrossq": case_coop_aencrossq,
    "coop_centralized_td3": case_coop_centralized_td3,
    "coop_sb3aen_td3": case_coop_sb3aen_td3,
    "coop_sb3aen_td3_bc": case_coop_sb3aen_td3_bc,
    "lift_aentd3": case_lift_aentd3,
    "lift_study_preset": case_lift_study_preset,
    "lift_centralized_td3": case_lift_centralized_td3,
    "zoo_team": case_zoo_team,
    "shipped_checkpoint": case_shipped_checkpoint,
}


def run_cases(names: list[str]) -> dict[str, dict[str, str]]:
    th.set_num_threads(1)
    results = {}
    for name in names:
        with tempfile.TemporaryDirectory(prefix=f"same_result_{name}_") as tmp:
            results[name] = CASES[name](Path(tmp))
        print(f"  {name}: {len(results[name])} fingerprints", file=sys.stderr, flush=True)
    return results


def compare(before: dict[str, dict[str, str]], after: dict[str, dict[str, str]]) -> list[tuple[str, str, str, str]]:
    diffs = []
    for case in after:
        if case not in before:
            diffs.append((case, "*", "(not recorded)", "ran"))
            continue
        for key in sorted(set(before[case]) | set(after[case])):
            old, new = before[case].get(key, "-"), after[case].get(key, "-")
            if old != new:
                diffs.append((case, key, old, new))
    return diffs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", metavar="FILE", help="record the fingerprints into FILE (JSON)")
    group.add_argument("--compare", metavar="FILE", help="compare against fingerprints recorded with --write")
    parser.add_argument("--cases", nargs="+", choices=sorted(CASES), default=list(CASES), help="cases to run (default: all)")
    args = parser.parse_args(argv)

    results = run_cases(args.cases)
    if args.write:
        from sb3_aen.common.files import atomic_write  # sb3_aen imported where used, as in the cases

        atomic_write(args.write, json.dumps(results, indent=2, sort_keys=True) + "\n")
        print("| case | fingerprints |\n|---|---|\n" + "\n".join(f"| {c} | {len(v)} |" for c, v in results.items()))
        print(f"written to {args.write}")
        return 0
    before = json.loads(Path(args.compare).read_text())
    diffs = compare(before, results)
    print("| case | fingerprints | result |\n|---|---|---|")
    for case, values in results.items():
        bad = [d for d in diffs if d[0] == case]
        print(f"| {case} | {len(values)} | {'same' if not bad else f'DIFFERENT ({len(bad)})'} |")
    for case, key, old, new in diffs:
        print(f"  {case} {key}: {old} -> {new}")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
