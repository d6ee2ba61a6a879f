"""Optuna search space of AEN-TD3, ITD3 and the centralized TD3 baseline for ``-optimize``.

rl-zoo3 calls a *sampler* ``(trial, n_actions, n_envs, additional_args) -> hyperparams`` for every trial,
and a *converter* ``trial.params -> hyperparams`` when ``--trial-id`` (or the best trial) of a stored study
is loaded back into a run. Both give the same hyperparameters; the converter returns the exploration noise
as ``noise_type``/``noise_std`` (rl-zoo3 builds the noise object from those when it reads a config), the
sampler as an ``action_noise`` object (it is applied after that step).

All three algorithms share one space so that the paper's comparison is tuned with the same budget:

================== ==================================== ===================================================
parameter          range                                why
================== ==================================== ===================================================
learning_rate      1e-4 .. 3e-3 (log)                   paper: 1e-3
batch_size         2**6 .. 2**9 (64 .. 512)             paper: 256
gamma              1 - [0.001 .. 0.05] (log)            200-step episodes: horizons of 20 .. 1000 steps
tau                0.001 .. 0.02 (log)                  paper: 0.005
train_freq         1 .. 8, gradient_steps = train_freq  one update per env step on average (as rl-zoo3)
noise_std          0.02 .. 0.4 (Gaussian)               paper: 0.1, rescaled [-1, 1] action units
warmup_action_std  None (uniform), 0.05, 0.1, 0.3       the lift's 2 cm limit ends uniform warm-ups early
net_arch           64x64, 128x128, 256x256, 400x300     paper: 128x128 (AEN-TD3), 256x256 (TD3)
================== ==================================== ===================================================
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.noise import NormalActionNoise

if TYPE_CHECKING:
    import optuna

NET_ARCHS: dict[str, list[int]] = {
    "64x64": [64, 64],
    "128x128": [128, 128],
    "256x256": [256, 256],
    "400x300": [400, 300],
}
WARMUP_ACTION_STDS: list[float | None] = [None, 0.05, 0.1, 0.3]
#: the names of the trial parameters (``trial.params``) of this search space
SEARCH_SPACE = (
    "learning_rate", "batch_size_pow", "one_minus_gamma", "tau", "train_freq", "noise_std", "warmup_action_std", "net_arch",
)  # fmt: skip


def _suggest(trial: optuna.Trial) -> dict[str, Any]:
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True),
        "batch_size_pow": trial.suggest_int("batch_size_pow", 6, 9),
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 0.001, 0.05, log=True),
        "tau": trial.suggest_float("tau", 0.001, 0.02, log=True),
        "train_freq": trial.suggest_int("train_freq", 1, 8),
        "noise_std": trial.suggest_float("noise_std", 0.02, 0.4),
        "warmup_action_std": trial.suggest_categorical("warmup_action_std", WARMUP_ACTION_STDS),
        "net_arch": trial.suggest_categorical("net_arch", list(NET_ARCHS)),
    }


def _core(params: dict[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(params) - set(SEARCH_SPACE))
    if unknown:
        raise ValueError(
            f"trial parameters {unknown} are not of the sb3_aen search space {list(SEARCH_SPACE)} "
            "(was the study made with another sampler?)"
        )
    out: dict[str, Any] = {}
    if "learning_rate" in params:
        out["learning_rate"] = float(params["learning_rate"])
    if "batch_size_pow" in params:
        out["batch_size"] = 2 ** int(params["batch_size_pow"])
    if "one_minus_gamma" in params:
        out["gamma"] = 1.0 - float(params["one_minus_gamma"])
    if "tau" in params:
        out["tau"] = float(params["tau"])
    if "train_freq" in params:
        out["train_freq"] = int(params["train_freq"])
        out["gradient_steps"] = int(params["train_freq"])
    if "warmup_action_std" in params:
        out["warmup_action_std"] = params["warmup_action_std"]
    if "net_arch" in params:
        out["policy_kwargs"] = {"net_arch": list(NET_ARCHS[params["net_arch"]])}
    return out


def convert_aen_td3_params(params: dict[str, Any]) -> dict[str, Any]:
    """``trial.params`` -> hyperparameters, as rl-zoo3 reads them from a config (``--trial-id``)."""
    out = _core(params)
    if "noise_std" in params:
        out["noise_type"] = "normal"
        out["noise_std"] = float(params["noise_std"])
    return out


def sample_aen_td3_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict[str, Any]) -> dict[str, Any]:
    """rl-zoo3 sampler: one trial's hyperparameters (``action_noise`` over the ``n_actions`` joint actions)."""
    params = _suggest(trial)
    trial.set_user_attr("gamma", 1.0 - params["one_minus_gamma"])
    trial.set_user_attr("batch_size", 2 ** params["batch_size_pow"])
    out = _core(params)
    out["action_noise"] = NormalActionNoise(mean=np.zeros(n_actions), sigma=params["noise_std"] * np.ones(n_actions))
    return out


def without_keys(func: Callable[..., dict[str, Any]], keys: Iterable[str]) -> Callable[..., dict[str, Any]]:
    """``func`` (the sampler or the converter) less the hyperparameters ``keys``, for an algorithm that does not take
    them (AEN-CrossQ has no target networks, so no ``tau``); the search space and ``trial.params`` stay the same."""
    dropped = tuple(keys)

    def wrapped(*args: Any, **kwargs: Any) -> dict[str, Any]:
        out = func(*args, **kwargs)
        for key in dropped:
            out.pop(key, None)
        return out

    wrapped.__name__ = wrapped.__qualname__ = f"{func.__name__}_without_{'_'.join(dropped)}"
    wrapped.__doc__ = func.__doc__
    return wrapped


__all__ = ["NET_ARCHS", "WARMUP_ACTION_STDS", "convert_aen_td3_params", "sample_aen_td3_params", "without_keys"]
