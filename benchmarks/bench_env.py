"""Control steps per second of the two-arm lift: backends, physics settings, stability, and the learning loop.

**Backends** (always, unless ``--skip-backends``). Three variants run the same action sequence (the scripted
reference lift, recorded once on the native backend) from the same grasped start, in this process, pinned to
one CPU core, interleaved step by step (so that load from other processes on a shared machine hits all three
alike):

- ``robosuite``: ``parallel_env(backend="robosuite").step`` (robosuite's ``env.step`` + the task);
- ``mujoco``:    ``parallel_env(backend="mujoco").step`` (the native backend + the task);
- ``bare mj_step``: ``mujoco.mj_step(model, data, nstep=125)`` on the native backend's compiled model,
  writing the same controls: the physics limit of the native backend.

Targets (issue 3): mujoco >= 4x robosuite, mujoco >= 0.9x bare physics.

**Physics settings** (always, unless ``--skip-physics``): ``parallel_env(physics=..., grip=...)`` for
reference / reference (robosuite's 2 ms Euler, 125 substeps), reference / holding (+ noslip), fast / reference
(10 ms implicitfast + gripper armature, 25 substeps) and fast / holding. Each replays its own scripted lift
(recorded closed loop on that setting, so every one is a real lift), interleaved step by step. Target: fast
>= 3x reference (CPU time).

**Stability** (``--stability``): uniform random actions in +-0.04 rad/s, 100 episodes at delta = 0.02 and 20 at
delta = 1.0 (no safety stop: the arms are free to squeeze the pot) per physics / grip, episode k reset with
``seed=k`` (start and action draws are reproducible); counts the steps whose ``infos["sim_unstable"]`` is True
(MuJoCo's divergence warnings fired; the env then ends the episode, so each is one blown-up episode).

**Learning loop** (``--learning``): env steps per second of an AEN-TD3 team (``sb3_aen.workflows.training``'s
``build_model`` with the committed ``sb3_aen/presets/aen_td3.yml``, ``learning_starts`` overridden to 200, one
gradient step per env step after it, ``torch.set_num_threads(1)``) trained for ``--learning-steps`` steps per
physics, one after the other (not interleaved): warm-up (scripted lift + noise, no gradient steps) and learning
rates separately.

Rates are reported on this process's CPU time (what one core delivers; the targets are checked on it) and wall
time. Reset time is ``env.reset()`` (restore of the cached grasped state).

Usage (pin it: ``taskset -c 0``; it also pins itself to the last core it may use)::

    python benchmarks/bench_env.py                       # backends + physics: ~1-2 min
    python benchmarks/bench_env.py --robosuite-steps 40  # quick: robosuite times only the first 40
    python benchmarks/bench_env.py --skip-backends --stability --learning   # ~6-8 min
    python benchmarks/bench_env.py --skip-backends --stability --stability-episodes 20 --stability-free-episodes 5
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from typing import Any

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


COMBOS = (("reference", "reference"), ("reference", "holding"), ("fast", "reference"), ("fast", "holding"))


def _combo_label(combo: tuple[str, str]) -> str:
    return f"{combo[0]} / {combo[1]}"


def time_physics(combos, repeats: int) -> tuple[dict, dict, dict]:
    """Seconds of ``env.step`` per (combo, clock), steps, and final pot height, each combination replaying its own
    scripted lift (recorded closed loop on it), the combinations stepped interleaved step by step."""
    from sb3_aen.envs.two_arm_lift import parallel_env

    envs = {c: parallel_env(physics=c[0], grip=c[1]) for c in combos}
    actions = {c: scripted_actions(env) for c, env in envs.items()}
    spent = {(c, clock): 0.0 for c in combos for clock in ("wall", "cpu")}
    count = dict.fromkeys(combos, 0)
    height = {}
    for _ in range(repeats):
        for env in envs.values():
            env.reset()
        for k in range(max(len(a) for a in actions.values())):
            for c, env in envs.items():
                if k >= len(actions[c]) or not env.agents:
                    continue
                wall, cpu = time.perf_counter(), time.process_time()
                _, _, _, _, infos = env.step(actions[c][k])
                spent[(c, "wall")] += time.perf_counter() - wall
                spent[(c, "cpu")] += time.process_time() - cpu
                count[c] += 1
                height[c] = infos["left"]["pot_height"]
    for env in envs.values():
        env.close()
    return spent, count, height


def stability(combo: tuple[str, str], episodes: int, delta: float, seed0: int = 0) -> dict[str, int]:
    """Uniform random actions: episodes, steps, steps flagged ``sim_unstable``, safety stops."""
    from sb3_aen.envs.two_arm_lift import parallel_env

    env = parallel_env(physics=combo[0], grip=combo[1], delta=delta)
    out = {"episodes": episodes, "steps": 0, "unstable": 0, "safety_stops": 0}
    for k in range(episodes):
        env.reset(seed=seed0 + k)  # seeds the (shared) action space: the action draws are reproducible
        while env.agents:
            actions = {a: env.action_space(a).sample() for a in env.agents}
            _, _, terms, _, infos = env.step(actions)
            out["steps"] += 1
            out["unstable"] += bool(infos["left"]["sim_unstable"])
            out["safety_stops"] += bool(terms["left"])
    env.close()
    return out


def learning_clock(learning_starts: int):
    """A team callback that notes the CPU and wall clocks when the warm-up ends (``learning_starts`` steps)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class LearningClock(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.at_start: tuple[float, float] | None = None

        def _on_step(self) -> bool:
            if self.at_start is None and self.num_timesteps >= learning_starts:
                self.at_start = (time.process_time(), time.perf_counter())
            return True

    return LearningClock()


def learning_rate(physics: str, grip: str, learning_starts: int, steps: int, seed: int = 0,
                  overrides: dict[str, Any] | None = None, untimed_steps: int = 0) -> dict[str, float]:
    """Env steps/s of an AEN-TD3 team on ``physics`` / ``grip``: warm-up and learning, CPU and wall.
    ``overrides``: more of the preset's hyperparameters (e.g. ``{"compile_update": True}``); ``untimed_steps``:
    learning steps after the warm-up left out of the learning figures (where ``torch.compile`` compiles)."""
    import torch

    from sb3_aen.workflows.training import build_model, resolve_run_config

    torch.set_num_threads(1)
    cfg = resolve_run_config("aen_td3", "two_arm_lift", overrides={"learning_starts": learning_starts, **(overrides or {})},
                             env_kwargs={"physics": physics, "grip": grip})
    team, penv = build_model(cfg, "two_arm_lift", "mujoco", seed)
    clock, timed = learning_clock(learning_starts), learning_clock(learning_starts + untimed_steps)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    team.learn(learning_starts + untimed_steps + steps, callback=[clock, timed])
    cpu1, wall1 = time.process_time(), time.perf_counter()
    penv.close()
    (cpu_warm, wall_warm), (cpu_mid, wall_mid) = clock.at_start, timed.at_start
    return {
        "warmup_cpu": learning_starts / (cpu_warm - cpu0),
        "warmup_wall": learning_starts / (wall_warm - wall0),
        "learn_cpu": steps / (cpu1 - cpu_mid),
        "learn_wall": steps / (wall1 - wall_mid),
        "total_cpu": cpu1 - cpu0,
    }


def _parse_combos(text: str) -> list[tuple[str, str]]:
    out = []
    for item in text.split(","):
        physics, _, grip = item.strip().partition("/")
        out.append((physics, grip or "reference"))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robosuite-steps", type=int, default=200, help="control steps timed on robosuite")
    parser.add_argument("--repeats", type=int, default=1, help="episodes timed (robosuite only up to --robosuite-steps)")
    parser.add_argument("--resets", type=int, default=50, help="resets timed per backend (median)")
    parser.add_argument("--skip-backends", action="store_true", help="skip the robosuite / mujoco / bare table")
    parser.add_argument("--skip-physics", action="store_true", help="skip the physics / grip table")
    parser.add_argument("--physics-combos", default=",".join(f"{p}/{g}" for p, g in COMBOS),
                        help="physics/grip pairs of the physics table")
    parser.add_argument("--stability", action="store_true", help="count simulation blow-ups under random actions")
    parser.add_argument("--stability-combos", default="reference/reference,fast/reference,fast/holding",
                        help="physics/grip pairs of the stability count")
    parser.add_argument("--stability-episodes", type=int, default=100, help="episodes at delta 0.02")
    parser.add_argument("--stability-free-episodes", type=int, default=20, help="episodes at delta 1.0")
    parser.add_argument("--learning", action="store_true", help="time an AEN-TD3 team's learning loop")
    parser.add_argument("--learning-combos", default="reference/reference,fast/reference,fast/holding",
                        help="physics/grip pairs of the learning-loop timing")
    parser.add_argument("--learning-starts", type=int, default=200, help="warm-up steps before learning")
    parser.add_argument("--learning-steps", type=int, default=1000, help="env steps timed after the warm-up")
    args = parser.parse_args(argv)
    pinned = _pin_one_core()

    import mujoco

    print(f"# bench_env: {platform.processor() or platform.machine()}, {pinned}, python {sys.version.split()[0]}, "
          f"mujoco {mujoco.__version__}, load average {os.getloadavg()[0]:.1f}")
    if not args.skip_backends:
        backends_table(args)
    if not args.skip_physics:
        physics_table(_parse_combos(args.physics_combos), args.repeats)
    if args.stability:
        stability_table(_parse_combos(args.stability_combos), args.stability_episodes, args.stability_free_episodes)
    if args.learning:
        learning_table(_parse_combos(args.learning_combos), args.learning_starts, args.learning_steps)
    return 0


def physics_table(combos, repeats: int) -> None:
    spent, count, height = time_physics(combos, repeats)
    print()
    print(f"## physics / grip: env.step under each setting's own scripted lift, {repeats} episode(s) each, "
          "interleaved step by step")
    print()
    print("| physics / grip | substeps | steps/s (CPU time) | vs reference / reference | steps/s (wall) | "
          "final pot height (m) |")
    print("|---|---:|---:|---:|---:|---:|")
    ref = ("reference", "reference")

    def rate(c, clock="cpu"):
        return count[c] / spent[(c, clock)]

    for c in combos:
        vs = f"{rate(c) / rate(ref):.2f}x" if ref in count else "-"
        print(f"| {_combo_label(c)} | {25 if c[0] == 'fast' else 125} | {rate(c):.1f} | {vs} | {rate(c, 'wall'):.1f} | "
              f"{height[c]:.3f} |")
    fast = ("fast", "reference")
    if ref in count and fast in count:
        ratio = rate(fast) / rate(ref)
        print()
        print(f"target (CPU time): fast >= 3x reference: {'PASS' if ratio >= 3 else 'FAIL'} ({ratio:.2f}x)")


def stability_table(combos, episodes: int, free_episodes: int) -> None:
    print()
    print("## stability: uniform random actions in +-0.04 rad/s, episode k reset with seed=k")
    print()
    print("| physics / grip | delta (m) | episodes | steps | steps with sim_unstable | safety stops | "
          "CPU s |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for c in combos:
        for delta, n in ((0.02, episodes), (1.0, free_episodes)):
            if n <= 0:
                continue
            cpu = time.process_time()
            r = stability(c, n, delta)
            print(f"| {_combo_label(c)} | {delta:g} | {r['episodes']} | {r['steps']} | {r['unstable']} | "
                  f"{r['safety_stops']} | {time.process_time() - cpu:.0f} |", flush=True)


def learning_table(combos, learning_starts: int, steps: int) -> None:
    print()
    print(f"## learning loop: AEN-TD3 team (sb3_aen/presets/aen_td3.yml, learning_starts {learning_starts}), "
          f"{steps} env steps of learning (one gradient step per agent each), torch threads 1, run one after another")
    print()
    print("| physics / grip | warm-up steps/s (CPU) | learning steps/s (CPU) | vs reference | learning steps/s (wall) | "
          "CPU s in all |")
    print("|---|---:|---:|---:|---:|---:|")
    results = {}
    for c in combos:
        results[c] = r = learning_rate(*c, learning_starts=learning_starts, steps=steps)
        ref = results.get(("reference", "reference"))
        vs = f"{r['learn_cpu'] / ref['learn_cpu']:.2f}x" if ref else "-"
        print(f"| {_combo_label(c)} | {r['warmup_cpu']:.1f} | {r['learn_cpu']:.1f} | {vs} | {r['learn_wall']:.1f} | "
              f"{r['total_cpu']:.0f} |", flush=True)


def backends_table(args) -> None:
    """The robosuite / mujoco / bare mj_step comparison (the reference physics)."""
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

    print()
    print("## backends (reference physics)")
    print()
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


if __name__ == "__main__":
    sys.exit(main())
