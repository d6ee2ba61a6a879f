"""The scripted reference lift on every physics x grip combination, at the nominal start and on perturbed starts.

For each combination of ``physics`` (reference / fast) and ``grip`` (reference / holding), runs
:class:`~sb3_aen.envs.two_arm_lift.ScriptedLift` from the nominal start and from the perturbed starts
``0 .. N-1`` (``init_noise``, default 1.0) and prints one markdown table: successes, the lowest final pot
height, the largest tilt, safety stops and unstable (diverged) steps. Target (issue 13): success at the nominal
start and on at least 19 of 20 perturbed starts for every combination.

Usage::

    python benchmarks/probe_scripted_starts.py                       # 20 starts, init_noise 1.0
    python benchmarks/probe_scripted_starts.py --starts 5 --combos fast/reference
    python benchmarks/probe_scripted_starts.py --out docs/results/scripted_starts.md
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "osmesa")

import numpy as np

from sb3_aen.common.files import atomic_path
from sb3_aen.envs.two_arm_lift import ScriptedLift, parallel_env

COMBOS = ("reference/reference", "reference/holding", "fast/reference", "fast/holding")


def lift_episode(env, lift: ScriptedLift, seed: int | None) -> dict:
    """One scripted episode; ``seed`` picks the start (``None``: the env's next start)."""
    obs, _ = env.reset(seed=seed)
    lift.reset()
    tilt = 0.0
    unstable = False
    info: dict = {}
    while env.agents:
        obs, _, _, _, infos = env.step(lift(obs))
        info = infos["left"]
        tilt = max(tilt, float(info["tilt"]))
        unstable |= bool(info.get("sim_unstable"))
    return {"success": bool(info.get("is_success")), "final": float(info["pot_height"]), "tilt": tilt,
            "stop": bool(info.get("safety_stop")), "unstable": unstable}


def probe(physics: str, grip: str, starts: int, init_noise: float) -> dict:
    t0 = time.process_time()
    nominal_env = parallel_env(physics=physics, grip=grip)
    nominal = lift_episode(nominal_env, ScriptedLift(nominal_env.model), seed=0)
    env = parallel_env(physics=physics, grip=grip, init_noise=init_noise)
    lift = ScriptedLift(env.model)
    episodes = [lift_episode(env, lift, seed=s) for s in range(starts)]
    return {
        "combo": f"{physics} / {grip}",
        "nominal": nominal,
        "successes": sum(e["success"] for e in episodes),
        "n": len(episodes),
        "lowest_final": min(e["final"] for e in episodes),
        "max_tilt_deg": float(np.degrees(max(e["tilt"] for e in episodes))),
        "stops": sum(e["stop"] for e in episodes),
        "unstable": sum(e["unstable"] for e in episodes),
        "cpu_s": time.process_time() - t0,
    }


def table(rows: list[dict], init_noise: float) -> str:
    lines = [
        f"| physics / grip | nominal start | perturbed starts (init_noise {init_noise:g}): success | lowest final height (m) "
        "| max tilt (deg) | safety stops | unstable episodes | CPU s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        nominal = r["nominal"]
        lines.append(
            f"| {r['combo']} | {'success' if nominal['success'] else 'FAIL'} ({nominal['final']:.3f} m) | "
            f"{r['successes']}/{r['n']} | {r['lowest_final']:.3f} | {r['max_tilt_deg']:.1f} | {r['stops']} | "
            f"{r['unstable']} | {r['cpu_s']:.0f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=20, help="perturbed starts 0..N-1 per combination")
    parser.add_argument("--init-noise", type=float, default=1.0)
    parser.add_argument("--combos", default=",".join(COMBOS), help="comma-separated physics/grip pairs")
    parser.add_argument("--out", help="also write the table (and the command) to this markdown file")
    args = parser.parse_args(argv)
    if args.starts < 1:
        parser.error("--starts must be >= 1")
    rows = []
    for combo in args.combos.split(","):
        physics, _, grip = combo.strip().partition("/")
        try:
            rows.append(probe(physics, grip or "reference", args.starts, args.init_noise))
        except ValueError as exc:
            parser.error(str(exc))
    text = table(rows, args.init_noise)
    print(text)
    if args.out:
        command = "python benchmarks/probe_scripted_starts.py " + " ".join(argv if argv is not None else sys.argv[1:])
        with atomic_path(args.out) as tmp, open(tmp, "w") as f:
            f.write(f"# Scripted lift on perturbed starts\n\n`{command.strip()}`\n\n{text}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
