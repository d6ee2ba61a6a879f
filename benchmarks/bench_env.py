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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robosuite-steps", type=int, default=200, help="control steps timed on robosuite")
    parser.add_argument("--repeats", type=int, default=1, help="episodes timed (robosuite only up to --robosuite-steps)")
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

    # bare physics: a second MjData on the native backend's compiled model, same controls, no env
    backend = env_mj.backend
    bare_model, bare_data = backend.model, mujoco.MjData(backend.model)
    int_ids, vel_ids, nstep = backend.layout.int_actuators, backend.layout.vel_actuators, backend.n_substeps
    velocities = np.zeros((n_total, 2, 6))
    for k, a in enumerate(actions):
        for r, agent in enumerate(AGENTS):
            velocities[k, r, list(ACTUATED_JOINTS)] = a[agent]

    def bare_step(k):
        bare_data.ctrl[int_ids] = velocities[k]
        bare_data.ctrl[vel_ids] = velocities[k]
        mujoco.mj_step(bare_model, bare_data, nstep=nstep)

    # Interleaved, step by step: the three variants advance through the same episode in lock-step, so
    # load from other processes on a shared machine hits all three alike. Both clocks are kept: wall
    # time and this process's CPU time (what one core delivers, unaffected by waiting for the CPU).
    clocks = {"wall": time.perf_counter, "cpu": time.process_time}
    spent = {(v, c): 0.0 for v in ("robosuite", "mujoco", "bare") for c in clocks}
    count = {"robosuite": 0, "mujoco": 0, "bare": 0}

    def timed(variant, fn):
        w, c = time.perf_counter(), time.process_time()
        fn()
        spent[(variant, "wall")] += time.perf_counter() - w
        spent[(variant, "cpu")] += time.process_time() - c
        count[variant] += 1

    n_rs = min(args.robosuite_steps, n_total)
    for _ in range(args.repeats):
        env_rs.reset()
        env_mj.reset()
        backend.start_state.restore(bare_model, bare_data)
        for k in range(n_total):
            if count["robosuite"] < n_rs:
                timed("robosuite", lambda k=k: env_rs.step(actions[k]))
            timed("mujoco", lambda k=k: env_mj.step(actions[k]))
            timed("bare", lambda k=k: bare_step(k))

    def rate(variant, clock):
        return count[variant] / spent[(variant, clock)]

    def time_reset(env):
        samples = []
        for _ in range(args.resets):
            if env.agents:
                env.step(actions[0])
            start = time.perf_counter()
            env.reset()
            samples.append(time.perf_counter() - start)
        return statistics.median(samples)

    reset_rs, reset_mj = time_reset(env_rs), time_reset(env_mj)

    print(f"# bench_env: {platform.processor() or platform.machine()}, {pinned}, python {sys.version.split()[0]}, "
          f"mujoco {mujoco.__version__}, load average {os.getloadavg()[0]:.1f}")
    print(f"# action sequence: scripted lift, {n_total} control steps at {env_mj.config.control_freq:g} Hz "
          f"({nstep} substeps of 2 ms); {count['robosuite']} robosuite steps, {count['mujoco']} of the others, "
          "interleaved step by step")
    print()
    print("| variant | steps/s (CPU time) | vs robosuite | vs bare | steps/s (wall) | vs robosuite | vs bare "
          "| reset (ms) | build (s) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    builds = {"robosuite": f"{build_rs:.2f}", "mujoco": f"{build_mj:.2f} first, {build_mj_cached:.3f} cached", "bare": "-"}
    resets = {"robosuite": f"{reset_rs * 1e3:.2f}", "mujoco": f"{reset_mj * 1e3:.3f}", "bare": "-"}
    labels = {"robosuite": "robosuite backend", "mujoco": "mujoco backend", "bare": "bare mj_step (same model)"}
    for v in ("robosuite", "mujoco", "bare"):
        cells = []
        for c in ("cpu", "wall"):
            r = rate(v, c)
            cells += [f"{r:.1f}", f"{r / rate('robosuite', c):.2f}x", f"{r / rate('bare', c):.2f}x"]
        print(f"| {labels[v]} | " + " | ".join(cells) + f" | {resets[v]} | {builds[v]} |")
    print()
    vs_rs, vs_bare = rate("mujoco", "cpu") / rate("robosuite", "cpu"), rate("mujoco", "cpu") / rate("bare", "cpu")
    print(f"targets (CPU time): mujoco >= 4x robosuite: {'PASS' if vs_rs >= 4 else 'FAIL'} ({vs_rs:.2f}x); "
          f"mujoco >= 0.9x bare: {'PASS' if vs_bare >= 0.9 else 'FAIL'} ({vs_bare:.2f}x)")
    env_rs.close()
    env_mj.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
