"""A rendered noise-free episode of a run's trained policy (GIF or MP4), through the env's offscreen renderer."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from sb3_aen.workflows.config import ConfigError
from sb3_aen.workflows.envs import make_parallel_env
from sb3_aen.workflows.evaluation import load_single, load_team, run_env_kwargs
from sb3_aen.workflows.runs import read_run


class _CentralizedPolicy:
    """A centralized (joint-view) SB3 model as a PettingZoo ``{agent: obs} -> {agent: action}`` policy."""

    def __init__(self, model: Any, env: Any) -> None:
        self.model, self.env = model, env
        self.agents = list(env.possible_agents)
        self.splits = np.cumsum([env.action_space(a).shape[0] for a in self.agents])[:-1]
        self.shared = getattr(env, "shared_observation_space", None) is not None

    def __call__(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        parts = [np.asarray(obs[a], dtype=np.float32) for a in self.agents]
        if self.shared:
            parts.append(np.asarray(self.env.shared_observation(), dtype=np.float32))
        action, _ = self.model.predict(np.concatenate(parts), deterministic=True)
        return dict(zip(self.agents, np.split(action, self.splits)))


class _TeamPolicy:
    def __init__(self, team: Any, env: Any) -> None:
        self.team, self.env = team, env

    def __call__(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        shared = np.asarray(self.env.shared_observation(), dtype=np.float32) if self.team.uses_shared_features else None
        return self.team.predict(obs, deterministic=True, shared_obs=shared)


def record_policy_video(
    env: Any,
    policy: Any,
    path: str | os.PathLike,
    frame_every: int = 1,
    fps: float | None = None,
    max_steps: int | None = None,
) -> dict[str, Any]:
    """One episode of ``policy`` (``{agent: obs} -> {agent: action}``) on a rendering PettingZoo env, keeping every
    ``frame_every``-th frame (software rendering costs ~0.2-0.6 s a frame on a CPU); played back at the env's
    rate by default (``fps = render_fps / frame_every``)."""
    from sb3_aen.envs.two_arm_lift import write_video

    if frame_every < 1:
        raise ConfigError(f"frame_every must be >= 1, got {frame_every}")
    obs, infos = env.reset()
    if hasattr(policy, "reset"):
        policy.reset()
    frames = [env.render()]
    last = next(iter(infos.values()), {})
    steps = 0
    while env.agents and (max_steps is None or steps < max_steps):
        obs, _, _, _, infos = env.step(policy(obs))
        last = next(iter(infos.values()), last)
        steps += 1
        if steps % frame_every == 0 or not env.agents:
            frames.append(env.render())
    rate = fps or env.metadata.get("render_fps", 4) / frame_every
    out = write_video(frames, path, fps=rate)
    return {**last, "path": str(out), "frames": len(frames), "steps": steps}


def record_run_video(
    run_dir: str | os.PathLike,
    out_file: str | os.PathLike,
    backend: str | None = None,
    delta: float | None = None,
    width: int = 480,
    height: int = 360,
    camera: str = "frontview",
    fps: float | None = None,
    max_steps: int | None = None,
    frame_every: int = 1,
) -> dict[str, Any]:
    """Render one noise-free episode of the run's policy to ``out_file`` (``.gif`` or ``.mp4``); ``frame_every=k``
    keeps every k-th step's frame (faster to render, played back at the same speed).

    :return: the last step's info (``pot_height``, ``is_success``, ...) plus ``path`` and ``frames``.
    """
    run = read_run(run_dir)
    if run.env != "two_arm_lift":
        raise ConfigError(f"{run.path}: the {run.env} env does not render; videos exist for the two-arm lift only")
    suffix = Path(out_file).suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ConfigError(f"video file must end in .gif or .mp4, got {str(out_file)!r}")
    backend, kwargs = run_env_kwargs(run, backend, delta)
    kwargs.update(render_mode="rgb_array", render_width=width, render_height=height, camera=camera)
    env = make_parallel_env(run.env, backend, kwargs)
    try:
        if run.kind == "team":
            policy: Any = _TeamPolicy(load_team(run.model_path, env), env)
        else:
            from sb3_aen.workflows.envs import make_single_env

            probe = make_single_env(run.env, backend, {k: v for k, v in kwargs.items() if not k.startswith("render")})
            model = load_single(run.model_path, probe)
            probe.close()
            policy = _CentralizedPolicy(model, env)
        return record_policy_video(env, policy, out_file, frame_every=frame_every, fps=fps, max_steps=max_steps)
    finally:
        env.close()
