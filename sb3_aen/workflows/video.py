"""A rendered noise-free episode of a run's trained policy (GIF or MP4), through the env's offscreen renderer."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from sb3_aen.common.rollout import FrameRecorder, rollout
from sb3_aen.envs.two_arm_lift import write_video
from sb3_aen.workflows.config import ConfigError
from sb3_aen.workflows.run_envs import make_parallel_env, make_single_env
from sb3_aen.workflows.evaluation import load_single, load_team, run_env_kwargs
from sb3_aen.workflows.runs import read_run


def record_policy_video(
    env: Any,
    policy: Any,
    path: str | os.PathLike,
    frame_every: int = 1,
    fps: float | None = None,
    max_steps: int | None = None,
) -> dict[str, Any]:
    """One noise-free episode of ``policy`` on a rendering PettingZoo env, keeping every ``frame_every``-th frame
    (software rendering costs ~0.2-0.6 s a frame on a CPU); played back at the env's rate by default
    (``fps = render_fps / frame_every``).

    :param policy: a team (:class:`~sb3_aen.Coordinator`), one SB3 model on the env's joint view (the centralized
        baseline), or a ``{agent: obs} -> {agent: action}`` callable (:func:`sb3_aen.common.rollout.as_actor`).
    :return: the last step's info (the first agent's) plus ``path``, ``frames`` and ``steps``.
    """
    if frame_every < 1:
        raise ConfigError(f"frame_every must be >= 1, got {frame_every}")
    frames = FrameRecorder(env, every=frame_every)
    episode = rollout(env, policy, recorders=[frames], max_steps=max_steps)
    rate = fps or env.metadata.get("render_fps", 4) / frame_every
    out = write_video(frames.frames, path, fps=rate)
    return {**episode.info, "path": str(out), "frames": len(frames.frames), "steps": episode.length}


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
            policy: Any = load_team(run.model_path, env)
        else:  # the centralized model acts on the joint view of the same PettingZoo env
            probe = make_single_env(run.env, backend, {k: v for k, v in kwargs.items() if not k.startswith("render")})
            policy = load_single(run.model_path, probe)
            probe.close()
        return record_policy_video(env, policy, out_file, frame_every=frame_every, fps=fps, max_steps=max_steps)
    finally:
        env.close()
