"""Demo of the scripted reference lift.

``python -m sb3_aen.envs.two_arm_lift.scripted_demo [--backend robosuite] [--video lift.gif]``
"""

from __future__ import annotations

import argparse

from sb3_aen.envs.two_arm_lift.env import parallel_env
from sb3_aen.envs.two_arm_lift.render import record_episode
from sb3_aen.envs.two_arm_lift.scripted import ScriptedLift


def main(argv: list[str] | None = None) -> int:
    """Demo: ``python -m sb3_aen.envs.two_arm_lift.scripted_demo [--backend robosuite] [--video lift.gif]``."""
    parser = argparse.ArgumentParser(description="Run the scripted reference lift and print what it achieved.")
    parser.add_argument("--backend", default="mujoco", choices=["mujoco", "robosuite"])
    parser.add_argument("--delta", type=float, default=0.02, help="safety limit (m)")
    parser.add_argument("--video", default=None, help="write a .gif or .mp4 of the episode")
    args = parser.parse_args(argv)
    env = parallel_env(backend=args.backend, delta=args.delta, render_mode="rgb_array" if args.video else None)
    lift = ScriptedLift(env.model)
    if args.video:
        info = record_episode(env, lift, args.video)
        print(f"wrote {info['path']} ({info['frames']} frames)")
    else:
        obs, _ = env.reset()
        info = {}
        while env.agents:
            obs, _, _, _, infos = env.step(lift(obs))
            info = infos["left"]
    print(
        f"backend={args.backend} steps={info['step']} pot_height={info['pot_height']:.3f} m "
        f"tilt={info['tilt_deg']:.4f} deg |d_t - d_0|={info['gripper_dist_dev'] * 1e3:.2f} mm "
        f"safety_stop={info['safety_stop']} is_success={info['is_success']}"
    )
    env.close()
    return 0 if info["is_success"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
