"""Why do learned lifts drop the pot? Scripted probes, then one learned checkpoint replayed with contact logging.

The learning study (docs/RESULTS.md) found noise-free episodes that lift the pot to ~1.4 m and then lose it
(final height 0.87-0.88 m, tilt ~1 rad) without tripping the safety limit. This script separates the causes:

1. the scripted lift (both grippers' orientation held by feedback) lifted higher, tilted (one arm lower),
   or with extra wrist rotation: does the grasp survive?
2. a learned checkpoint (``--run``): at which step does which gripper lose contact with the pot, and how far
   had that gripper's axis turned from vertical?

    python benchmarks/probe_pot_drop.py                       # scripted probes only
    python benchmarks/probe_pot_drop.py --run runs/study/td3/td3_seed2 runs/study/aen_td3/aen_td3_seed1
"""

from __future__ import annotations

import argparse

import numpy as np

from sb3_aen.envs.two_arm_lift import parallel_env
from sb3_aen.envs.two_arm_lift.scripted import ScriptedLift
from sb3_aen.envs.two_arm_lift.task import AGENTS


def scripted_episode(env, lift: float = 0.52, right_lag: float = 0.0, wrist_extra: float = 0.0) -> dict[str, float]:
    obs, _ = env.reset()
    left, right = ScriptedLift(env.model, lift=lift), ScriptedLift(env.model, lift=lift - right_lag)
    heights, tilts, devs = [], [], []
    for _ in range(env.config.horizon):
        acts = {"left": left.arm_action("left", obs["left"][:6]), "right": right.arm_action("right", obs["right"][:6])}
        for a in AGENTS:
            acts[a][2] += wrist_extra
        obs, _, term, trunc, info = env.step(acts)
        heights.append(info["left"]["pot_height"])
        tilts.append(info["left"]["tilt"])
        devs.append(info["left"]["gripper_dist_dev"])
        if term["left"] or trunc["left"]:
            break
    return {
        "steps": len(heights),
        "max_height": max(heights),
        "final_height": heights[-1],
        "max_tilt": max(tilts),
        "max_dev_cm": 100 * max(devs),
        "safety_stop": bool(term["left"]),
    }


def gripper_contacts(env) -> set[int]:
    """Which grippers (0 = left, 1 = right) touch the pot now."""
    model, data, pot = env.model, env.backend.data, env.backend.index.pot_body
    touching = set()
    for i in range(data.ncon):
        bodies = {int(model.geom_bodyid[data.contact[i].geom1]), int(model.geom_bodyid[data.contact[i].geom2])}
        if pot not in bodies:
            continue
        for body in bodies - {pot}:
            name = model.body(body).name
            for g in (0, 1):
                if name.startswith(f"gripper{g}_"):
                    touching.add(g)
    return touching


def replay(run_dir: str) -> None:
    from sb3_aen.workflows.evaluation import load_run_policy, make_eval_env, run_env_kwargs
    from sb3_aen.workflows.runs import read_run

    run = read_run(run_dir)
    backend, kwargs = run_env_kwargs(run)
    env = make_eval_env(run, backend, kwargs)
    policy = load_run_policy(run, env)
    team = run.kind == "team"
    lift = env if team else env.unwrapped.parallel  # the PettingZoo env behind the centralized view
    obs, _ = env.reset()
    index, data = lift.backend.index, lift.backend.data
    for step in range(1, lift.config.horizon + 1):
        if team:
            shared = np.asarray(lift.shared_observation(), dtype=np.float32) if policy._shared_on else None
            obs, _, terms, truncs, infos = env.step(policy.predict(obs, deterministic=True, shared_obs=shared))
            info, done = infos["left"], any(terms.values()) or any(truncs.values())
        else:
            obs, _, term, trunc, info = env.step(policy.predict(obs, deterministic=True)[0])
            done = term or trunc
        touching = gripper_contacts(lift)
        if touching != {0, 1} or done:
            axes = [data.site_xmat[index.grip_site[g]].reshape(3, 3)[:, 2] for g in (0, 1)]
            turned = [float(np.degrees(np.arccos(min(1.0, -a[2])))) for a in axes]
            print(
                f"{run_dir}: step {step}: grippers touching the pot {sorted(touching)} (0 left, 1 right); pot height "
                f"{info['pot_height']:.3f} m, tilt {np.degrees(info['tilt']):.1f} deg; gripper axes off vertical: "
                f"left {turned[0]:.1f} deg, right {turned[1]:.1f} deg"
            )
            return


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", nargs="*", default=[], help="run folders whose noise-free episode to replay")
    args = parser.parse_args(argv)
    env = parallel_env()
    print("| scripted probe | steps | max height (m) | final height (m) | max tilt (rad) | max gripper dev (cm) | "
          "safety stop |")
    print("|---|---|---|---|---|---|---|")
    probes = [("lift 0.52 m (the default)", {}), ("lift 0.70 m", {"lift": 0.70})]
    probes += [(f"right arm lifts {lag * 100:.0f} cm less", {"right_lag": lag}) for lag in (0.04, 0.08, 0.12)]
    probes += [(f"wrist_1 +{w} rad/s on both arms", {"wrist_extra": w}) for w in (0.004, 0.008)]
    for label, kwargs in probes:
        r = scripted_episode(env, **kwargs)
        print(
            f"| {label} | {r['steps']} | {r['max_height']:.3f} | {r['final_height']:.3f} | {r['max_tilt']:.3f} | "
            f"{r['max_dev_cm']:.2f} | {'yes' if r['safety_stop'] else 'no'} |"
        )
    for run in args.run:
        replay(run)


if __name__ == "__main__":
    main()
