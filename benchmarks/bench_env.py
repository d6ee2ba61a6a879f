"""Control steps per second of the two-arm lift: robosuite backend vs native MuJoCo backend vs bare physics.

All three run the same action sequence (the scripted reference lift, recorded once on the native
backend) from the same grasped start, in this process, pinned to one CPU core, interleaved step by
step (so that load from other processes on a shared machine hits all three alike):

- ``robosuite``: ``parallel_env(backend="robosuite").step`` (robosuite's ``env.step`` + the task);
- ``mujoco``:    ``parallel_env(backend="mujoco").step`` (the native backend + the task);
- ``bare mj_step``: ``mujoco.mj_step(model, data, nstep=125)`` on the native backend's compiled model,
  writing the same controls: the physics limit of the native backend.

Rates are reported on two clocks: this process's CPU time (what one core delivers; the targets are
checked on it) and wall time. Reset time is ``env.reset()`` (restore of the cached grasped state).
Targets (issue 3): mujoco >= 4x robosuite, mujoco >= 0.9x bare physics.

Usage::

    python benchmarks/bench_env.py                       # one 200-step episode of each
    python benchmarks/bench_env.py --robosuite-steps 40  # quick: robosuite times only the first 40
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

os.environ.setdefault("MUJOCO_GL", "osmesa")
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core: no BLAS thread pools


def _pin_one_core() -> str:
    try:
        cores = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cores[-1]})
        return f"pinned to core {cores[-1]}"
    except (AttributeError, OSError):
        return "not pinned"


VARIANTS = ("robosuite", "mujoco", "bare")
LABELS = {"robosuite": "robosuite backend", "mujoco": "mujoco backend", "bare": "bare mj_step (same model)"}


def scripted_actions(env) -> list[dict]:
    """The action sequence: the scripted reference lift, closed loop on ``env``."""
    from sb3_aen.envs.two_arm_lift import ScriptedLift

    obs, _ = env.reset()
    controller = ScriptedLift(env.model)
    actions = []
    while env.agents:
        actions.append(controller(obs))
        obs, *_ = env.step(actions[-1])
    return actions


class BarePhysics:
    """``mj_step(model, data, nstep)`` on the native backend's compiled model with the same controls."""

    def __init__(self, backend, actions: list[dict]) -> None:
        import mujoco
        import numpy as np

        from sb3_aen.envs.two_arm_lift.task import ACTUATED_JOINTS, AGENTS

        self.mujoco, self.backend = mujoco, backend
        self.model, self.data = backend.model, mujoco.MjData(backend.model)
        self.velocities = np.zeros((len(actions), 2, 6))
        for k, a in enumerate(actions):
            for r, agent in enumerate(AGENTS):
                self.velocities[k, r, list(ACTUATED_JOINTS)] = a[agent]

    def reset(self) -> None:
        self.backend.start_state.restore(self.model, self.data)

    def step(self, k: int) -> None:
        layout = self.backend.layout
        self.data.ctrl[layout.int_actuators] = self.velocities[k]
        self.data.ctrl[layout.vel_actuators] = self.velocities[k]
        self.mujoco.mj_step(self.model, self.data, nstep=self.backend.n_substeps)


def time_interleaved(env_rs, env_mj, bare: BarePhysics, actions, robosuite_steps: int, repeats: int):
    """Seconds spent and steps taken per (variant, clock).

    The three variants advance through the same episode in lock-step, so load from other processes on
    a shared machine hits all three alike. Two clocks: wall time, and this process's CPU time (what
    one core delivers, unaffected by waiting for the CPU).
    """
    spent = {(v, c): 0.0 for v in VARIANTS for c in ("wall", "cpu")}
    count = dict.fromkeys(VARIANTS, 0)

    def timed(variant, fn, *args):
        wall, cpu = time.perf_counter(), time.process_time()
        fn(*args)
        spent[(variant, "wall")] += time.perf_counter() - wall
        spent[(variant, "cpu")] += time.process_time() - cpu
        count[variant] += 1

    for _ in range(repeats):
        env_rs.reset()
        env_mj.reset()
        bare.reset()
        for k, action in enumerate(actions):
            if count["robosuite"] < robosuite_steps:
                timed("robosuite", env_rs.step, action)
            timed("mujoco", env_mj.step, action)
            timed("bare", bare.step, k)
    return spent, count


def time_reset(env, action, resets: int) -> float:
    """Median seconds of ``env.reset()`` after one step."""
    samples = []
    for _ in range(resets):
        if env.agents:
            env.step(action)
        start = time.perf_counter()
        env.reset()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robosuite-steps", type=int, default=200, help="control steps timed on robosuite")
    parser.add_argument("--repeats", type=int, default=1, help="episodes timed (robosuite only up to --robosuite-steps)")
    parser.add_argument("--resets", type=int, default=50, help="resets timed per backend (median)")
    args = parser.parse_args(argv)
    pinned = _pin_one_core()

    import mujoco

    from sb3_aen.envs.two_arm_lift import parallel_env

    t0 = time.perf_counter()
    env_mj = parallel_env(backend="mujoco")
    build_mj = time.perf_counter() - t0  # includes building robosuite once for the scene (cached after)
    t0 = time.perf_counter()
    env_rs = parallel_env(backend="robosuite")
    build_rs = time.perf_counter() - t0
    t0 = time.perf_counter()
    parallel_env(backend="mujoco").close()
    build_mj_cached = time.perf_counter() - t0

    actions = scripted_actions(env_mj)
    bare = BarePhysics(env_mj.backend, actions)
    spent, count = time_interleaved(env_rs, env_mj, bare, actions, min(args.robosuite_steps, len(actions)), args.repeats)
    reset_rs, reset_mj = time_reset(env_rs, actions[0], args.resets), time_reset(env_mj, actions[0], args.resets)

    def rate(variant, clock):
        return count[variant] / spent[(variant, clock)]

    print(f"# bench_env: {platform.processor() or platform.machine()}, {pinned}, python {sys.version.split()[0]}, "
          f"mujoco {mujoco.__version__}, load average {os.getloadavg()[0]:.1f}")
    print(f"# action sequence: scripted lift, {len(actions)} control steps at {env_mj.config.control_freq:g} Hz "
          f"({env_mj.backend.n_substeps} substeps of 2 ms); {count['robosuite']} robosuite steps, "
          f"{count['mujoco']} of the others, interleaved step by step")
    print()
    print("| variant | steps/s (CPU time) | vs robosuite | vs bare | steps/s (wall) | vs robosuite | vs bare "
          "| reset (ms) | build (s) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    builds = {"robosuite": f"{build_rs:.2f}", "mujoco": f"{build_mj:.2f} first, {build_mj_cached:.3f} cached", "bare": "-"}
    resets = {"robosuite": f"{reset_rs * 1e3:.2f}", "mujoco": f"{reset_mj * 1e3:.3f}", "bare": "-"}
    for v in VARIANTS:
        cells = []
        for c in ("cpu", "wall"):
            r = rate(v, c)
            cells += [f"{r:.1f}", f"{r / rate('robosuite', c):.2f}x", f"{r / rate('bare', c):.2f}x"]
        print(f"| {LABELS[v]} | " + " | ".join(cells) + f" | {resets[v]} | {builds[v]} |")
    print()
    vs_rs, vs_bare = rate("mujoco", "cpu") / rate("robosuite", "cpu"), rate("mujoco", "cpu") / rate("bare", "cpu")
    print(f"targets (CPU time): mujoco >= 4x robosuite: {'PASS' if vs_rs >= 4 else 'FAIL'} ({vs_rs:.2f}x); "
          f"mujoco >= 0.9x bare: {'PASS' if vs_bare >= 0.9 else 'FAIL'} ({vs_bare:.2f}x)")
    env_rs.close()
    env_mj.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
