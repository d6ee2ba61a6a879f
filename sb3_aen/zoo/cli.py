"""``python -m sb3_aen.zoo <command> [rl-zoo3 options]``: rl-zoo3's own scripts with our algorithms registered.

Commands: ``train`` (rl-zoo3's ``train``: training, ``-optimize``, ``--trial-id``...), ``enjoy`` (rl-zoo3's
``enjoy``: run / evaluate a trained zip), ``plot_train``, ``plot_from_file``, ``all_plots``.

Differences from ``python -m rl_zoo3.cli``, all additive:

- ``--algo aen_td3`` / ``itd3`` / ``aen_sac`` / ``aen_tqc`` / ``aen_crossq`` / ``centralized_td3`` are ours (see
  :mod:`sb3_aen.zoo.registration`);
  every rl-zoo3 algorithm, ``td3`` included, is rl-zoo3's own;
- without ``--conf-file``, ``train`` of one of ours reads our preset ``sb3_aen/presets/<algo>.yml`` (for
  ``centralized_td3`` only when it has an entry for ``--env``; otherwise rl-zoo3's own ``td3.yml``, whose
  hyperparameters fit our TD3, which is SB3's TD3 without its extra arguments);
- ``--trial-id 0`` loads trial 0 (rl-zoo3 2.9 ignores it, see :mod:`sb3_aen.zoo.experiment`);
- ``enjoy`` on our envs (which have no human renderer) implies ``--no-render``.

rl-zoo3 is imported by the command that runs it (lazy imports), so that the usage text comes fast.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import yaml

from sb3_aen import presets, registry
from sb3_aen.zoo.registration import ZOO_NAMES, register, spec_of, zoo_name

USAGE = """usage: python -m sb3_aen.zoo {train,enjoy,plot_train,plot_from_file,all_plots} [rl-zoo3 options]

  train   rl-zoo3's train (also -optimize, --storage, --study-name, --trial-id) with the algorithms
          aen_td3 (AEN-TD3 team), itd3 (independent-TD3 team), aen_sac (AEN-SAC team), aen_tqc
          (AEN-TQC team), aen_crossq (AEN-CrossQ team) and centralized_td3 (sb3-aen's centralized TD3
          baseline) added to rl-zoo3's own
  enjoy   rl-zoo3's enjoy: load a trained zip from the log folder and run it, printing episode returns

Run `python -m sb3_aen.zoo train --help` for the options. See docs/zoo.md.
"""


def hyperparams_dir() -> Path:
    """Our presets' folder (``sb3_aen/presets/``, package data: a wheel install has it too)."""
    return presets.directory()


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
    """The hyperparameter file for rl-zoo3's ``--algo algo`` when ``train`` was given no ``--conf-file``.

    One of ours: its preset; ``centralized_td3`` on an env the preset does not list: rl-zoo3's own ``td3.yml``
    (our TD3 is SB3's TD3 without its extra arguments). An rl-zoo3 algorithm: ``None`` (rl-zoo3's own file)."""
    spec = spec_of(algo)
    if spec is None:
        return None
    file = hyperparams_dir() / spec.preset
    if spec.kind == registry.TEAM or not file.is_file():
        return file
    if env_id in (yaml.safe_load(file.read_text()) or {}):
        return file
    import rl_zoo3

    zoo_file = Path(rl_zoo3.__file__).resolve().parent / "hyperparams" / f"{spec.name}.yml"
    return zoo_file if zoo_file.is_file() else file


def _check_renamed(algo: str, env_id: str) -> None:
    """A clear error for ``--algo td3`` on our envs without ``--conf-file``: rl-zoo3's own TD3 has no entry for
    them, ours is ``centralized_td3`` (rl-zoo3 alone would fail with 'Hyperparameters not found')."""
    if algo in ZOO_NAMES and env_id.startswith("sb3_aen/"):
        raise SystemExit(
            f"python -m sb3_aen.zoo train: error: --algo {algo} is rl-zoo3's own {algo}, which has no hyperparameters "
            f"for {env_id}; sb3-aen's centralized baseline is --algo {zoo_name(algo)} (or pass --conf-file)"
        )


def _train(argv: list[str]) -> None:
    import rl_zoo3.train

    from sb3_aen.zoo.experiment import ZooExperimentManager

    if not _has(argv, "-conf", "--conf-file"):
        algo, env_id = _option(argv, "--algo") or "ppo", _option(argv, "--env") or "CartPole-v1"
        _check_renamed(algo, env_id)
        conf = default_conf_file(algo, env_id)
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
