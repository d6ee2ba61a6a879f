"""Where the real team loop's time goes, per env step: the loop itself, instrumented (issue 38 item 1).

``profile_team_step.py`` times each piece alone; this one times the pieces inside ``team.learn``, where they
run with cold caches and with everything around them. An AEN-TD3 team from the committed preset (local actors,
fast physics, one torch thread) learns ``--warmup`` steps (its warm-up and its first gradient steps: the compiled
step compiles there), then ``--steps`` more with each phase of the loop wrapped by a CPU-time timer (the time of
a nested phase is its own, not its parent's):

- **env step**: the joint env's ``step`` (and its reset at an episode end);
- **act**: both agents' action choice (``predict`` on the agent's view, its noise);
- **AEN estimate stored** / **buffer add**: the a^o computed for each transition and the replay buffer's ``add``;
- **agent callbacks** / **team callback**: the per-agent callback lists and the team's (progress, metrics);
- **replay sample**: the minibatch draws;
- **gradient step**: what is left of the learners' ``train``: with ``compile_update`` the compiled program
  (**compiled program**) and its Python around it (Adam's scalars, the noise, the copy of the losses for the
  logger); eager, all of the step's arithmetic;
- **record, other**: the rest of each agent's SB3 bookkeeping (``_record``: info buffer, progress, locals);
- **loop, other**: the Coordinator's loop outside every phase.

The parts (env step + gradient steps, the sampling included) against the loop is issue 38's overhead figure.

    MUJOCO_GL=osmesa taskset -c 0 python benchmarks/profile_team_loop.py [--eager] [--steps 600]
"""

from __future__ import annotations

import argparse
import os
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MUJOCO_GL", "osmesa")

PARTS = ("env step", "replay sample", "gradient step", "compiled program")


class PhaseTimer:
    """Exclusive CPU time per phase: entering a phase stops the clock of the one it interrupts."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = defaultdict(float)
        self.stack: list[str] = []
        self.last = time.process_time()

    def enter(self, phase: str) -> None:
        now = time.process_time()
        if self.stack:
            self.totals[self.stack[-1]] += now - self.last
        self.stack.append(phase)
        self.last = now

    def exit(self) -> None:
        now = time.process_time()
        self.totals[self.stack.pop()] += now - self.last
        self.last = now

    def wrap(self, owner: Any, name: str, phase: str) -> None:
        """Replace ``owner.name`` (an instance's method or attribute) by a timed call of it."""
        inner: Callable[..., Any] = getattr(owner, name)
        if getattr(inner, "_phase", None) is not None:
            return

        def timed(*args: Any, **kwargs: Any) -> Any:
            self.enter(phase)
            try:
                return inner(*args, **kwargs)
            finally:
                self.exit()

        timed._phase = phase  # type: ignore[attr-defined]
        setattr(owner, name, timed)


def instrument(team: Any, timer: PhaseTimer) -> None:
    """Wrap the team's loop phases (and, on their first call, the pieces created inside ``learn``)."""
    timer.wrap(team, "_step_env", "env step")
    timer.wrap(team, "_act", "act")
    timer.wrap(team, "_record", "record, other")
    for model in team.models.values():
        timer.wrap(model.replay_buffer, "add", "buffer add")
        timer.wrap(model.replay_buffer, "sample", "replay sample")
        if hasattr(model, "_estimate_scaled"):
            timer.wrap(model, "_estimate_scaled", "AEN estimate stored")
        train = model.train

        def train_and_wrap_program(*args: Any, _model: Any = model, _train: Any = train, **kwargs: Any) -> Any:
            update = _model.__dict__.get("_compiled_update")
            if update is not None:
                timer.wrap(update, "run", "compiled program")
            return _train(*args, **kwargs)

        model.train = train_and_wrap_program
        timer.wrap(model, "train", "gradient step")
    setup_agents, init_team_callback = team._setup_agents, team._init_team_callback

    def setup_and_wrap(*args: Any, **kwargs: Any) -> Any:
        states = setup_agents(*args, **kwargs)
        for state in states.values():
            timer.wrap(state.callback, "on_step", "agent callbacks")
        return states

    def team_callback_and_wrap(*args: Any, **kwargs: Any) -> Any:
        callback = init_team_callback(*args, **kwargs)
        timer.wrap(callback, "on_step", "team callback")
        return callback

    team._setup_agents, team._init_team_callback = setup_and_wrap, team_callback_and_wrap


def profile(compiled: bool, warmup: int, steps: int, seed: int = 0) -> tuple[dict[str, float], float]:
    """(ms per env step by phase, loop ms per env step) of ``steps`` steps after ``warmup``."""
    import torch as th

    from sb3_aen.workflows.training import build_model, resolve_run_config

    th.set_num_threads(1)
    cfg = resolve_run_config("aen_td3", "two_arm_lift",
                             overrides={"learning_starts": min(200, warmup // 2), "compile_update": compiled},
                             env_kwargs={"physics": "fast", "init_noise": 1.0})
    team, penv = build_model(cfg, "two_arm_lift", "mujoco", seed)
    team.learn(warmup)
    timer = PhaseTimer()
    instrument(team, timer)
    timer.enter("loop, other")
    t0 = time.process_time()
    team.learn(steps, reset_num_timesteps=False)
    loop_ms = (time.process_time() - t0) / steps * 1e3
    timer.exit()
    penv.close()
    return {phase: total / steps * 1e3 for phase, total in timer.totals.items()}, loop_ms


ORDER = ("env step", "act", "AEN estimate stored", "buffer add", "agent callbacks", "team callback", "record, other",
         "replay sample", "gradient step", "compiled program", "loop, other")


def table(rows: dict[str, tuple[dict[str, float], float]]) -> str:
    """One column per variant: ms per env step and share of its loop."""
    names = list(rows)
    out = ["| phase (CPU ms per team env step) | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for phase in ORDER:
        if not any(phase in phases for phases, _ in rows.values()):
            continue
        cells = [f"{phases[phase]:.2f} ({phases[phase] / loop:.0%})" if phase in phases else "-"
                 for phases, loop in rows.values()]
        out.append(f"| {phase} | " + " | ".join(cells) + " |")
    parts = [sum(phases.get(p, 0.0) for p in PARTS) for phases, _ in rows.values()]
    out.append("| **parts: env step + gradient steps (sampling included)** | "
               + " | ".join(f"{p:.2f}" for p in parts) + " |")
    out.append("| **loop step (team.learn)** | " + " | ".join(f"**{loop:.2f}** ({1000 / loop:.1f}/s)"
                                                        for _, loop in rows.values()) + " |")
    out.append("| **overhead: loop minus parts** | " + " | ".join(
        f"{loop - p:.2f} ({(loop - p) / loop:.0%})" for p, (_, loop) in zip(parts, rows.values(), strict=True)) + " |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--warmup", type=int, default=400, help="team steps learned before timing (the compile)")
    parser.add_argument("--steps", type=int, default=600, help="team loop steps timed")
    parser.add_argument("--variants", nargs="+", default=["compiled", "eager"], choices=["compiled", "eager"])
    args = parser.parse_args(argv)
    if args.warmup < 2 or args.steps < 1:
        parser.error("--warmup must be >= 2 and --steps >= 1")
    rows = {name: profile(name == "compiled", args.warmup, args.steps) for name in args.variants}
    print(f"AEN-TD3 lift team (preset, local actors, fast physics), {args.steps} steps after {args.warmup}; "
          "CPU time, one torch thread")
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
