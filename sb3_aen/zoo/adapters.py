"""Between rl-zoo3's single-learner world and a team's multi-agent one: the env and noise adapters of the facade.

rl-zoo3 hands :class:`~sb3_aen.zoo.team_facade.AENTeam` what it hands any SB3 model: the *centralized* gymnasium
env (joint observation, joint action) in a one-env ``DummyVecEnv``, and one ``action_noise`` over the joint
action. A team's :class:`~sb3_aen.multiagent.Coordinator` needs a PettingZoo ``ParallelEnv`` and one noise per
agent. This module converts:

- :func:`find_parallel_env`: the PettingZoo env behind the centralized gymnasium env (where the team reads its
  agents and spaces from);
- :func:`single_gym_env`: the one gymnasium env to step out of what rl-zoo3 or a user passes (refusing what a
  team cannot step: several envs, subprocesses, observation-changing VecEnv wrappers);
- :class:`JointEnvAsParallel`: the PettingZoo face of that gymnasium env (the team steps it, so rl-zoo3's
  ``Monitor`` still sees every step; each agent gets its part of the joint observation);
- :class:`SpacesOnlyParallelEnv`: the agents and spaces of a team loaded without an env;
- :func:`split_action_noise`: rl-zoo3's joint ``action_noise`` as one noise per agent.

How a joint observation/action splits is :class:`~sb3_aen.zoo.structure.TeamStructure`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

from sb3_aen.multiagent import CentralizedEnv
from sb3_aen.zoo.structure import TeamStructure


# -- the env rl-zoo3 gives us --------------------------------------------------------------------------------
def find_parallel_env(env: gym.Env) -> Any:
    """The PettingZoo ``ParallelEnv`` behind a centralized gymnasium env (``.parallel`` or ``.env`` of ``unwrapped``)."""
    base = env.unwrapped
    for attr in ("parallel", "env", "par_env", "aec_env"):
        candidate = getattr(base, attr, None)
        if candidate is not None and getattr(candidate, "possible_agents", None) and callable(
            getattr(candidate, "observation_space", None)
        ):
            return candidate
    raise TypeError(
        f"{type(base).__name__} is not a centralized view of a multi-agent env: a team algorithm needs the PettingZoo "
        "ParallelEnv behind it as `env.unwrapped.parallel` (or `.env`), as sb3_aen/TwoArmLift-v0 and "
        "sb3_aen/CooperativeLift-v0 provide. Wrap a ParallelEnv with sb3_aen.multiagent.CentralizedEnv."
    )


def single_gym_env(env: Any) -> tuple[gym.Env, VecEnv]:
    """(the one gymnasium env to step, the VecEnv to report as ``get_env()``) for what rl-zoo3 or a user passes."""
    if isinstance(env, str):
        env = gym.make(env)
    if isinstance(env, ParallelEnv) or (not isinstance(env, (gym.Env, VecEnv)) and hasattr(env, "possible_agents")):
        env = CentralizedEnv(env)
    if isinstance(env, VecEnvWrapper):
        raise ValueError(
            f"a team algorithm cannot train through {type(env).__name__}: the agents act on their own slices of the "
            "raw joint observation. Remove `normalize` / `frame_stack` / `vec_env_wrapper` from the hyperparameters."
        )
    if isinstance(env, VecEnv):
        if env.num_envs != 1:
            raise ValueError(
                f"a team algorithm steps one joint env, but got a VecEnv of {env.num_envs} envs: set `n_envs: 1` in the "
                "hyperparameters (the team's learners take one step each per joint step)"
            )
        if not isinstance(env, DummyVecEnv):
            raise ValueError(
                f"a team algorithm needs the joint env in this process, got {type(env).__name__}: use `--vec-env dummy`"
            )
        return env.envs[0], env
    if isinstance(env, gym.Env):
        return env, DummyVecEnv([lambda: env])
    raise TypeError(
        f"env must be a gymnasium env id, env or single-env DummyVecEnv (or a PettingZoo ParallelEnv), got {env!r}"
    )


class JointEnvAsParallel(ParallelEnv):
    """PettingZoo face of a centralized gymnasium env: the team steps ``gym_env`` itself, agents get their parts.

    The reward, termination and truncation of the joint step are every agent's (a cooperative task);
    every agent's info is the joint env's info.

    :param gym_env: the centralized env (wrappers such as ``Monitor`` included).
    :param structure: how its observation and action split into the agents' parts.
    """

    metadata: ClassVar[dict[str, Any]] = {"name": "sb3_aen_joint_view", "is_parallelizable": True}

    def __init__(self, gym_env: gym.Env, structure: TeamStructure) -> None:
        structure.check_centralized(gym_env.observation_space, gym_env.action_space, f"env {gym_env}")
        self.gym_env = gym_env
        self.structure = structure
        self.possible_agents = list(structure.agents)
        self.agents: list[str] = []
        self.observation_spaces = dict(structure.observation_spaces)
        self.action_spaces = dict(structure.action_spaces)
        self.shared_observation_space = structure.shared_space
        self._shared: np.ndarray | None = None

    def observation_space(self, agent: str) -> gym.spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gym.spaces.Box:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        obs, info = self.gym_env.reset(seed=seed, options=options)
        parts, self._shared = self.structure.split_observation(obs)
        self.agents = list(self.possible_agents)
        return parts, {a: dict(info) for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("JointEnvAsParallel.step() called after the episode ended; call reset() first")
        obs, reward, terminated, truncated, info = self.gym_env.step(self.structure.join_actions(actions))
        parts, self._shared = self.structure.split_observation(obs)
        agents = self.agents
        if terminated or truncated:
            self.agents = []
        return (
            parts,
            {a: float(reward) for a in agents},
            {a: bool(terminated) for a in agents},
            {a: bool(truncated) for a in agents},
            {a: dict(info) for a in agents},
        )

    def shared_observation(self) -> np.ndarray | None:
        return None if self._shared is None else np.array(self._shared, dtype=np.float32)

    def close(self) -> None:
        pass  # the VecEnv that owns gym_env closes it


class SpacesOnlyParallelEnv(ParallelEnv):
    """The agents and spaces of a saved team, for a team loaded without an env (it can act, not be stepped)."""

    metadata: ClassVar[dict[str, Any]] = {"name": "sb3_aen_spaces_only"}

    def __init__(self, structure: TeamStructure) -> None:
        self.structure = structure
        self.possible_agents = list(structure.agents)
        self.agents: list[str] = []
        self.shared_observation_space = structure.shared_space

    def observation_space(self, agent: str) -> gym.spaces.Box:
        return self.structure.observation_spaces[agent]

    def action_space(self, agent: str) -> gym.spaces.Box:
        return self.structure.action_spaces[agent]

    def _refuse(self, *args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("this team was loaded without an env; pass env= to load() or call set_env() to train it")

    reset = step = shared_observation = _refuse  # type: ignore[assignment]


# -- the joint exploration noise rl-zoo3 builds ----------------------------------------------------------------
def split_action_noise(noise: Any, structure: TeamStructure) -> dict[str, ActionNoise | None]:
    """Per-agent exploration noise from rl-zoo3's joint ``action_noise`` (built on the joint action's size).

    A Normal / Ornstein-Uhlenbeck noise over the joint action becomes one noise per agent over its slice; a
    noise already of one agent's size (all agents the same size) is copied per agent; ``{agent: noise}`` is used
    as given.
    """
    agents = structure.agents
    if noise is None:
        return {a: None for a in agents}
    if isinstance(noise, Mapping):
        missing = [a for a in agents if a not in noise]
        if missing:
            raise ValueError(f"action_noise dict has no entry for agents {missing}")
        return {a: noise[a] for a in agents}
    if not isinstance(noise, (NormalActionNoise, OrnsteinUhlenbeckActionNoise)):
        raise TypeError(
            f"a team splits the joint action_noise per agent; {type(noise).__name__} is not supported "
            "(use noise_type normal or ornstein-uhlenbeck, or pass {agent: noise})"
        )
    mu, sigma = np.asarray(noise._mu), np.asarray(noise._sigma)
    sizes = {a: structure.action_spaces[a].shape[0] for a in agents}
    joint = mu.shape[-1:] == (structure.action_dim,)
    if not joint and not all(mu.shape[-1:] == (n,) for n in sizes.values()):
        raise ValueError(
            f"action_noise has size {mu.shape[-1:]}; expected the joint action size {structure.action_dim} "
            f"or one agent's size ({sizes})"
        )
    slices = structure.action_slices()

    def part(x: Any) -> Any:
        if x is None:
            return None
        x = np.asarray(x)
        return x[..., slices[agent]].copy() if joint else x.copy()

    out: dict[str, ActionNoise | None] = {}
    for agent in agents:
        if isinstance(noise, OrnsteinUhlenbeckActionNoise):
            out[agent] = OrnsteinUhlenbeckActionNoise(
                part(mu),
                part(sigma),
                theta=noise._theta,
                dt=noise._dt,
                initial_noise=part(noise.initial_noise),
                dtype=noise._dtype,
            )
        else:
            out[agent] = NormalActionNoise(part(mu), part(sigma), dtype=noise._dtype)
    return out


__all__ = [
    "JointEnvAsParallel",
    "SpacesOnlyParallelEnv",
    "find_parallel_env",
    "single_gym_env",
    "split_action_noise",
]
