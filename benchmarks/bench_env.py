"""Control steps per second of the two-arm lift: robosuite backend vs native MuJoCo backend vs bare physics.

All three run the same action sequence (the scripted reference lift, recorded once on the native
backend) from the same grasped start, one after another in this process, pinned to one CPU core:

- ``robosuite``: ``parallel_env(backend="robosuite").step`` (robosuite's ``env.step`` + the task);
- ``mujoco``:    ``parallel_env(backend="mujoco").step`` (the native backend + the task);
- ``bare mj_step``: ``mujoco.mj_step(model, data, nstep=125)`` on the native backend's compiled model,
  writing the same controls: the physics limit of the native backend.

Reset time is ``env.reset()`` (restore of the cached grasped state). Targets (issue 3): mujoco >= 4x
robosuite, mujoco >= 0.9x bare physics.

Usage::

    python benchmarks/bench_env.py                 # full: 1 robosuite episode, 3 of the others
    python benchmarks/bench_env.py --robosuite-steps 40 --repeats 1   # quick
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

os.environ.setdefault("MUJOCO_GL", "osmesa")


def _pin_one_core() -> str:
    try:
        cores = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cores[-1]})
        return f"pinned to core {cores[-1]}"
    except (AttributeError, OSError):
        return "not pinned"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robosuite-steps", type=int, default=200, help="control steps timed on robosuite")
    parser.add_argument("--repeats", type=int, default=3, help="episodes timed on mujoco and bare physics (median)")
    parser.add_argument("--resets", type=int, default=50, help="resets timed per backend (median)")
    args = parser.parse_args(argv)
    pinned = _pin_one_core()

    import mujoco
    import numpy as np

    from sb3_aen.envs.two_arm_lift import ScriptedLift, parallel_env
    from sb3_aen.envs.two_arm_lift.task import ACTUATED_JOINTS, AGENTS

    t0 = time.perf_counter()
    env_mj = parallel_env(backend="mujoco")
    build_mj = time.perf_counter() - t0  # includes building robosuite once for the scene (cached after)
    t0 = time.perf_counter()
    env_rs = parallel_env(backend="robosuite")
    build_rs = time.perf_counter() - t0
    t0 = time.perf_counter()
    parallel_env(backend="mujoco").close()
    build_mj_cached = time.perf_counter() - t0

    # the action sequence: the scripted lift on the native backend
    obs, _ = env_mj.reset()
    ctl = ScriptedLift(env_mj.model)
    actions = []
    while env_mj.agents:
        a = ctl(obs)
        actions.append(a)
        obs, *_ = env_mj.step(a)
    n_total = len(actions)

    def time_env(env, n):
        env.reset()
        start = time.perf_counter()
        for a in actions[:n]:
            env.step(a)
        return n / (time.perf_counter() - start)

    def time_bare(n):
        backend = env_mj.backend
        model = backend.model
        data = mujoco.MjData(model)
        backend.start_state.restore(model, data)
        velocities = np.zeros((n, 2, 6))
        for k, a in enumerate(actions[:n]):
            for r, agent in enumerate(AGENTS):
                velocities[k, r, list(ACTUATED_JOINTS)] = a[agent]
        int_ids, vel_ids, nstep = backend.layout.int_actuators, backend.layout.vel_actuators, backend.n_substeps
        start = time.perf_counter()
        for v in velocities:
            data.ctrl[int_ids] = v
            data.ctrl[vel_ids] = v
            mujoco.mj_step(model, data, nstep=nstep)
        return n / (time.perf_counter() - start)

    def time_reset(env):
        samples = []
        for _ in range(args.resets):
            env.step(actions[0]) if env.agents else None
            start = time.perf_counter()
            env.reset()
            samples.append(time.perf_counter() - start)
        return statistics.median(samples)

    n_rs = min(args.robosuite_steps, n_total)
    rs = time_env(env_rs, n_rs)
    mj = statistics.median(time_env(env_mj, n_total) for _ in range(args.repeats))
    bare = statistics.median(time_bare(n_total) for _ in range(args.repeats))
    reset_rs, reset_mj = time_reset(env_rs), time_reset(env_mj)

    print(f"# bench_env: {platform.processor() or platform.machine()}, {pinned}, python {sys.version.split()[0]}, "
          f"mujoco {mujoco.__version__}")
    print(f"# action sequence: scripted lift, {n_total} control steps at {env_mj.config.control_freq:g} Hz "
          f"({env_mj.backend.n_substeps} substeps of 2 ms); robosuite timed on the first {n_rs}")
    print()
    print("| variant | control steps/s | vs robosuite | vs bare mj_step | reset (ms) | build (s) |")
    print("|---|---:|---:|---:|---:|---:|")
    print(f"| robosuite backend | {rs:.1f} | 1.00x | {rs / bare:.2f}x | {reset_rs * 1e3:.2f} | {build_rs:.2f} |")
    print(f"| mujoco backend | {mj:.1f} | {mj / rs:.2f}x | {mj / bare:.2f}x | {reset_mj * 1e3:.3f} | "
          f"{build_mj:.2f} (first), {build_mj_cached:.2f} (cached) |")
    print(f"| bare mj_step (same model) | {bare:.1f} | {bare / rs:.2f}x | 1.00x | - | - |")
    print()
    ok_rs, ok_bare = mj >= 4 * rs, mj >= 0.9 * bare
    print(f"targets: mujoco >= 4x robosuite: {'PASS' if ok_rs else 'FAIL'} ({mj / rs:.2f}x); "
          f"mujoco >= 0.9x bare: {'PASS' if ok_bare else 'FAIL'} ({mj / bare:.2f}x)")
    env_rs.close()
    env_mj.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
