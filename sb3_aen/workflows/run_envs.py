"""Building the envs a run trains and evaluates on, from (env name, backend, env kwargs)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym

from sb3_aen.envs import TWO_ARM_LIFT_ID  # registers the id
from sb3_aen.envs.cooperative import parallel_env as cooperative_env
from sb3_aen.workflows.config import ConfigError, check_backend, check_env


def make_parallel_env(env: str, backend: str = "mujoco", env_kwargs: Mapping[str, Any] | None = None, **extra: Any) -> Any:
    """The PettingZoo ``ParallelEnv`` of a run: the two-arm lift (``backend``) or the cooperative bar-lift."""
    env = check_env(env)
    kwargs = {**dict(env_kwargs or {}), **extra}
    try:
        if env == "two_arm_lift":
            from sb3_aen.envs.two_arm_lift import parallel_env  # heavy: MuJoCo; the cooperative env needs none

            return parallel_env(backend=check_backend(backend), **kwargs)
        kwargs.pop("render_mode", None)
        return cooperative_env(**kwargs)
    except TypeError as exc:  # unknown keyword argument of the cooperative env
        raise ConfigError(f"env_kwargs {dict(env_kwargs or {})} do not fit the {env} env: {exc}") from None
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"bad env_kwargs for the {env} env: {exc}{_robosuite_hint(backend, kwargs)}") from None


def make_single_env(env: str, backend: str = "mujoco", env_kwargs: Mapping[str, Any] | None = None, **extra: Any) -> Any:
    """The centralized gymnasium env of a run (joint observation and action): ``sb3_aen/TwoArmLift-v0``, or the
    cooperative bar-lift through :class:`~sb3_aen.multiagent.CentralizedEnv`."""
    env = check_env(env)
    kwargs = {**dict(env_kwargs or {}), **extra}
    if env == "two_arm_lift":
        if kwargs.get("render_mode") not in (None, "rgb_array"):
            # gym.make would wrap an rgb_array env in HumanRendering for "human" (a pygame window, pygame missing)
            raise ConfigError(f"bad env_kwargs for the two_arm_lift env: render_mode must be None or 'rgb_array', got "
                              f"{kwargs['render_mode']!r} (`sb3-aen video` writes what the camera sees)")
        try:
            return gym.make(TWO_ARM_LIFT_ID, backend=check_backend(backend), **kwargs)
        except ValueError as exc:
            if isinstance(exc, ConfigError):
                raise
            raise ConfigError(f"bad env_kwargs for the two_arm_lift env: {exc}{_robosuite_hint(backend, kwargs)}") from None
    from sb3_aen.multiagent import CentralizedEnv  # heavy: torch/SB3 (the multi-agent layer)

    include_shared = bool(kwargs.get("shared_features", True))
    return CentralizedEnv(make_parallel_env(env, backend, kwargs), include_shared=include_shared)


def _robosuite_hint(backend: str, kwargs: Mapping[str, Any]) -> str:
    """How to run a preset's lift settings (fast physics, perturbed starts) on the robosuite backend, which has neither."""
    if backend != "robosuite" or (kwargs.get("physics", "reference") == "reference" and not kwargs.get("init_noise")):
        return ""
    return ("; the presets train on physics='fast' with init_noise=1.0: "
            "add --set env_kwargs.physics=reference env_kwargs.init_noise=0")


def env_factory(env: str, backend: str, env_kwargs: Mapping[str, Any] | None) -> Any:
    """A picklable zero-argument factory of :func:`make_single_env` (for ``SubprocVecEnv``)."""
    return _SingleEnvFactory(env, backend, dict(env_kwargs or {}))


class _SingleEnvFactory:
    def __init__(self, env: str, backend: str, env_kwargs: dict[str, Any]) -> None:
        self.env, self.backend, self.env_kwargs = env, backend, env_kwargs

    def __call__(self) -> Any:
        return make_single_env(self.env, self.backend, self.env_kwargs)


def set_delta_kwarg(env: str, env_kwargs: Mapping[str, Any], delta: float | None) -> dict[str, Any]:
    """``env_kwargs`` with the safety limit set (only the two-arm lift has one)."""
    kwargs = dict(env_kwargs)
    if delta is not None:
        if check_env(env) != "two_arm_lift":
            raise ConfigError(f"the {env} env has no safety limit delta")
        kwargs["delta"] = float(delta)
    return kwargs
