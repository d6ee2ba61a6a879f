"""``python -m sb3_aen.zoo <command> [rl-zoo3 options]``: rl-zoo3's own scripts with our algorithms registered.

Commands: ``train`` (rl-zoo3's ``train``: training, ``-optimize``, ``--trial-id``...), ``enjoy`` (rl-zoo3's
``enjoy``: run / evaluate a trained zip), ``plot_train``, ``plot_from_file``, ``all_plots``.

Differences from ``python -m rl_zoo3.cli``, all additive:

- ``--algo aen_td3`` / ``itd3`` / ``td3`` are ours (see :mod:`sb3_aen.zoo.registration`);
- without ``--conf-file``, ``train`` reads our ``zoo_hyperparams/<algo>.yml`` (for ``td3`` only when it has
  an entry for ``--env``; otherwise rl-zoo3's own file);
- ``--trial-id 0`` loads trial 0 (rl-zoo3 2.9 ignores it, see :mod:`sb3_aen.zoo.experiment`);
- ``enjoy`` on our envs (which have no human renderer) implies ``--no-render``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import yaml

from sb3_aen.zoo.registration import register

USAGE = """usage: python -m sb3_aen.zoo {train,enjoy,plot_train,plot_from_file,all_plots} [rl-zoo3 options]

  train   rl-zoo3's train (also -optimize, --storage, --study-name, --trial-id) with the algorithms
          aen_td3 (AEN-TD3 team), itd3 (independent-TD3 team) and td3 (centralized TD3 baseline) registered
  enjoy   rl-zoo3's enjoy: load a trained zip from the log folder and run it, printing episode returns

Run `python -m sb3_aen.zoo train --help` for the options. See docs/zoo.md.
"""

_TEAM_ALGOS = ("aen_td3", "itd3")


def hyperparams_dir() -> Path | None:
    """Our ``zoo_hyperparams/`` folder: next to the package (a source checkout), else in the current folder."""
    import sb3_aen

    for candidate in (Path(sb3_aen.__file__).resolve().parent.parent / "zoo_hyperparams", Path.cwd() / "zoo_hyperparams"):
        if candidate.is_dir():
            return candidate
    return None


def _option(argv: Sequence[str], *names: str) -> str | None:
    for k, arg in enumerate(argv):
        for name in names:
            if arg == name and k + 1 < len(argv):
                return argv[k + 1]
            if arg.startswith(name + "="):
                return arg.split("=", 1)[1]
    return None


def _has(argv: Sequence[str], *names: str) -> bool:
    return any(arg == n or arg.startswith(n + "=") for arg in argv for n in names)


def default_conf_file(algo: str, env_id: str) -> Path | None:
    """Our hyperparameter file for ``algo`` when ``train`` was given no ``--conf-file``."""
    folder = hyperparams_dir()
    if folder is None:
        return None
    file = folder / f"{algo}.yml"
    if not file.is_file():
        return None
    if algo in _TEAM_ALGOS:
        return file
    entries = yaml.safe_load(file.read_text()) or {}
    return file if env_id in entries else None


def _train(argv: list[str]) -> None:
    import rl_zoo3.train

    from sb3_aen.zoo.experiment import ZooExperimentManager

    if not _has(argv, "-conf", "--conf-file"):
        algo = _option(argv, "--algo") or "ppo"
        conf = default_conf_file(algo, _option(argv, "--env") or "CartPole-v1")
        if conf is not None:
            argv = [*argv, "--conf-file", str(conf)]
    if not _has(argv, "--num-threads"):
        # torch's default (one thread per core) oversubscribes as soon as two processes run, e.g. `-optimize`
        # with 2 workers: 4 trials took 161-170 s against 14-25 s with one thread each. `sb3-aen train` does the same.
        argv = [*argv, "--num-threads", "1"]
    # rl-zoo3's train() builds `ExperimentManager` from its module namespace.
    rl_zoo3.train.ExperimentManager = ZooExperimentManager  # type: ignore[misc]
    sys.argv = ["python -m sb3_aen.zoo train", *argv]
    rl_zoo3.train.train()


def latest_experiment_with_model(folder: Path, algo: str, env_id: str, best: bool = False) -> int | None:
    """The highest experiment id under ``folder/algo/`` whose folder holds a trained model.

    rl-zoo3's ``enjoy`` takes the highest id whatever it holds, and ``-optimize`` leaves model-less experiment
    folders behind, so `train`, `-optimize`, `enjoy` in that order failed with a raw ``ValueError``."""
    name = env_id.replace("/", "-")
    model = "best_model.zip" if best else f"{name}.zip"
    ids = []
    for path in (folder / algo).glob(f"{name}_*"):
        suffix = path.name[len(name) + 1:]
        if suffix.isdigit() and (path / model).is_file():
            ids.append(int(suffix))
    return max(ids, default=None)


def _enjoy(argv: list[str]) -> None:
    from rl_zoo3.enjoy import enjoy

    env_id = _option(argv, "--env") or ""
    if env_id.startswith("sb3_aen/") and not _has(argv, "--no-render"):
        argv = [*argv, "--no-render"]
    if (_option(argv, "--exp-id") or "0") == "0" and not _has(argv, "--load-checkpoint", "--load-last-checkpoint"):
        folder = Path(_option(argv, "-f", "--folder") or "rl-trained-agents")
        algo = _option(argv, "--algo") or "ppo"
        found = latest_experiment_with_model(folder, algo, env_id or "CartPole-v1", best=_has(argv, "--load-best"))
        if found is None:
            raise SystemExit(f"python -m sb3_aen.zoo enjoy: error: no trained model under {folder / algo} for {env_id} "
                             "(folders left by -optimize hold none): train one first, or pass --exp-id")
        argv = [*argv, "--exp-id", str(found)]
    sys.argv = ["python -m sb3_aen.zoo enjoy", *argv]
    enjoy()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m sb3_aen.zoo``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(USAGE)
        return 0
    command, rest = args[0], args[1:]
    register()
    if command == "train":
        _train(rest)
    elif command == "enjoy":
        _enjoy(rest)
    elif command in ("plot_train", "plot_from_file", "all_plots"):
        from rl_zoo3 import plots

        sys.argv = [f"python -m sb3_aen.zoo {command}", *rest]
        getattr(plots, command)()
    else:
        print(f"unknown command {command!r}\n\n{USAGE}", file=sys.stderr)
        return 2
    return 0
