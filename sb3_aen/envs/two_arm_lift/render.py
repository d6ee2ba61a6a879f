"""Offscreen frames (``render_mode="rgb_array"``) and a GIF/MP4 writer.

Frames are rendered on the CPU through OSMesa: ``MUJOCO_GL`` must be ``osmesa`` (or ``egl`` with a
GPU) before ``mujoco`` is first imported; ``import sb3_aen.envs`` sets ``osmesa`` as the default. On
Debian/Ubuntu OSMesa is the ``libosmesa6`` package.

Both backends render the same way: the physics state's ``qpos`` is copied into a separate, unmodified
compile of robosuite's scene (with all visual geoms), so the picture never depends on the pruning the
fast backend does for speed.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import mujoco
import numpy as np

from sb3_aen.common.files import atomic_path
from sb3_aen.common.rollout import FrameRecorder, rollout


class FrameRenderer:
    """Render RGB frames of the scene for a given ``qpos``.

    :param xml: robosuite's scene XML (full visuals).
    :param width: frame width in pixels.
    :param height: frame height in pixels.
    :param camera: camera name in the scene, e.g. ``"frontview"``.
    """

    def __init__(self, xml: str, width: int = 480, height: int = 480, camera: str = "frontview") -> None:
        self.model = mujoco.MjModel.from_xml_string(xml)
        if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            names = [self.model.camera(i).name for i in range(self.model.ncam)]
            raise ValueError(f"unknown camera {camera!r}; the scene has {names}")
        self.model.vis.global_.offwidth = max(int(width), self.model.vis.global_.offwidth)
        self.model.vis.global_.offheight = max(int(height), self.model.vis.global_.offheight)
        self.data = mujoco.MjData(self.model)
        self.width, self.height, self.camera = int(width), int(height), camera
        self._renderer: mujoco.Renderer | None = None
        # robosuite's sites (grip-site cylinders, handle markers) are debugging aids: hide them all
        self.scene_option = mujoco.MjvOption()
        self.scene_option.sitegroup[:] = 0

    def render(self, qpos: np.ndarray) -> np.ndarray:
        """(height, width, 3) uint8 frame of the scene at ``qpos``."""
        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(self.model, height=self.height, width=self.width)
            except Exception as exc:  # no OpenGL context: say what to install
                raise RuntimeError(
                    f"offscreen rendering failed ({exc}); set MUJOCO_GL=osmesa before importing mujoco and "
                    "install OSMesa (Debian/Ubuntu: apt-get install libosmesa6)"
                ) from exc
        self.data.qpos[:] = qpos
        mujoco.mj_forward(self.model, self.data)
        self._renderer.update_scene(self.data, camera=self.camera, scene_option=self.scene_option)
        return self._renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def write_video(frames: Sequence[np.ndarray] | Iterable[np.ndarray], path: str | os.PathLike, fps: float = 4) -> Path:
    """Write frames to ``path``: ``.gif`` (imageio) or ``.mp4`` (imageio-ffmpeg). Returns the path.

    The file is written to a temporary name next to ``path`` and moved into place when complete, so
    an interrupted call leaves nothing half-written.
    """
    import imageio.v2 as imageio  # heavy: imageio and Pillow, only when a video is written

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"video path must end in .gif or .mp4, got {str(path)!r}")
    frames = [np.asarray(f, dtype=np.uint8) for f in frames]
    if not frames:
        raise ValueError("no frames to write")
    with atomic_path(path) as tmp:
        if suffix == ".gif":
            imageio.mimsave(tmp, frames, duration=1000.0 / fps, loop=0)
        else:
            imageio.mimsave(tmp, frames, fps=fps, macro_block_size=1)
    return path


def record_episode(
    env,
    policy: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]],
    path: str | os.PathLike,
    *,
    fps: float | None = None,
    max_steps: int | None = None,
) -> dict:
    """Run one episode of a PettingZoo env with ``render_mode="rgb_array"`` and write it as GIF/MP4.

    :param env: a :class:`~sb3_aen.envs.two_arm_lift.TwoArmLiftParallelEnv` (or any parallel env that renders).
    :param policy: ``{agent: observation} -> {agent: action}`` (or a team or an SB3 model:
        :func:`sb3_aen.common.rollout.as_actor`); its ``reset()``, if it has one, is called after the env's.
    :param path: output file, ``.gif`` or ``.mp4``.
    :param fps: frames per second of the video (default: the env's ``render_fps``).
    :param max_steps: stop after this many steps (default: the episode's end).
    :return: the last step's infos of the first agent, plus ``"path"`` and ``"frames"``.
    """
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError("record_episode needs an env made with render_mode='rgb_array'")
    frames = FrameRecorder(env)
    episode = rollout(env, policy, recorders=[frames], max_steps=max_steps)
    out = write_video(frames.frames, path, fps=fps or env.metadata.get("render_fps", 4))
    return {**episode.info, "path": str(out), "frames": len(frames.frames)}
