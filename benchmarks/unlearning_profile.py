"""What changes first when a team unlearns the lift (issue 36 item 2): actor, critic or AEN.

Takes one seed's run folder and its snapshots, and a reference snapshot that holds the lift. The reference team
plays a start noise-free (the nominal one on the run's training physics by default); on the states of that
episode, every snapshot's networks are read, per agent:

- ``actor``: RMS difference of the snapshot's action from the reference's, in SB3's rescaled [-1, 1] units;
- ``Q(ref)``: the mean of the snapshot's first critic on (x, the reference's action, its own AEN's estimate):
  how it values the behaviour that lifted; ``Q(own)``: the same for its own action;
- ``AEN``: RMS error of its AEN's estimate against the partner's action in the reference episode (rescaled);

and each snapshot's own nominal episode (final height, lifted or not). Writes ``--out`` (markdown + ``.json``).

    python benchmarks/unlearning_profile.py docs/results/study_local/teams/aen_td3_local_seed5 --reference 20000 \\
        --out docs/results/steadiness/unlearning_profile_seed5.md
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from sb3_aen.common.files import write_table_and_record
from sb3_aen.workflows.evaluation import (
    JUDGE_INIT_NOISE,
    evaluate_policy,
    load_run_policy,
    make_eval_env,
    run_env_kwargs,
)
from sb3_aen.workflows.runs import read_run


def reference_episode(team: Any, env: Any, seed: int) -> tuple[dict[str, list[np.ndarray]], dict[str, list[np.ndarray]]]:
    """Each agent's view x_t and action a_t (env units) over the team's noise-free episode from ``reset(seed=seed)``."""
    obs, _ = env.reset(seed=seed)
    views: dict[str, list[np.ndarray]] = {a: [] for a in team.agents}
    actions: dict[str, list[np.ndarray]] = {a: [] for a in team.agents}
    done = False
    while not done:
        shared = team._shared_now() if team._uses_shared else None
        act = team.predict(obs, deterministic=True)
        for agent in team.agents:
            views[agent].append(team.specs[agent].observation(obs, shared))
            actions[agent].append(np.asarray(act[agent]))
        obs, _, terminations, truncations, _ = env.step(act)
        done = any(terminations.values()) or any(truncations.values())
    return views, actions


def read_networks(model: Any, x: np.ndarray, ref_action: np.ndarray, partner_action: np.ndarray) -> dict[str, float]:
    policy = model.policy
    with th.no_grad():
        obs = th.as_tensor(x, dtype=th.float32)
        own = model.actor(obs)
        ref = th.as_tensor(policy.scale_action(ref_action), dtype=th.float32)
        out = {"actor_rms": float(((own - ref) ** 2).mean().sqrt())}
        if model.aen is not None:
            estimate = model.aen(obs)
            partner = th.as_tensor(policy.scale_partner_action(partner_action), dtype=th.float32)
            out["aen_rms"] = float(((estimate - partner) ** 2).mean().sqrt())
        else:
            estimate = None
        out["q_ref"] = float(model.critic.q1_forward(obs, policy.critic_input(ref, estimate)).mean())
        out["q_own"] = float(model.critic.q1_forward(obs, policy.critic_input(own, estimate)).mean())
    return out


def profile(run_dir: Path, reference: int, steps: list[int] | None, start: int | None = None,
            physics: str | None = None) -> dict[str, Any]:
    snapshots = {int(p.name): p for p in (run_dir / "snapshots").iterdir() if p.name.isdigit()}
    if reference not in snapshots:
        raise SystemExit(f"no snapshot at {reference} steps in {run_dir / 'snapshots'} (there are {sorted(snapshots)})")
    chosen = sorted(snapshots) if steps is None else steps
    ref_run = read_run(snapshots[reference])
    backend, kwargs = run_env_kwargs(ref_run, None, physics=physics)  # noise-free; the run's physics by default
    if start is not None:  # the judges' perturbed start ``start`` (reset(seed=start) on the perturbed bank)
        kwargs = {**kwargs, "init_noise": JUDGE_INIT_NOISE}
    seed = 0 if start is None else start
    env = make_eval_env(ref_run, backend, kwargs)
    try:
        ref_team = load_run_policy(ref_run, env)
        views, actions = reference_episode(ref_team, env, seed)
        agents = list(ref_team.agents)
        rows = []
        for step in chosen:
            run = read_run(snapshots[step])
            team = load_run_policy(run, env)
            own_episode = evaluate_policy(team, env, run.kind, seeds=[seed])
            row: dict[str, Any] = {"steps": step, "lifts": bool(own_episode["successes"]),
                                   "final_height": float(own_episode["final_height"]), "agents": {}}
            for agent in agents:
                partner = [a for a in agents if a != agent]
                partner_action = np.concatenate([np.stack(actions[p]) for p in partner], axis=1)
                row["agents"][agent] = read_networks(team.models[agent], np.stack(views[agent]),
                                                     np.stack(actions[agent]), partner_action)
            rows.append(row)
    finally:
        env.close()
    return {"run": str(run_dir), "reference": reference, "start": start, "physics": kwargs.get("physics", "reference"),
            "episode_steps": len(views[agents[0]]), "rows": rows}


def format_table(result: dict[str, Any], command: str) -> str:
    agents = list(result["rows"][0]["agents"])
    head = " | ".join(f"{a}: actor / Q(ref) / Q(own) / AEN" for a in agents)
    lines = ["# What changes first when a team unlearns the lift (issue 36)", "", "```bash", command, "```", "",
             f"On the {result['episode_steps']} states of the {result['reference'] // 1000}k snapshot's noise-free "
             f"episode from {'the nominal start' if result['start'] is None else 'perturbed start ' + str(result['start'])}"
             f" ({result['physics']} physics): actor = RMS difference from that snapshot's action, Q(ref) / "
             "Q(own) = mean first-critic value of its action / of the snapshot's own, AEN = RMS error of the "
             "estimate against the partner's action there (rescaled units).", "",
             f"| snapshot | its own episode | {head} |", "|---|---|" + "---|" * len(agents)]
    for row in result["rows"]:
        cells = []
        for a in agents:
            v = row["agents"][a]
            aen = f"{v['aen_rms']:.3f}" if "aen_rms" in v else "-"
            cells.append(f"{v['actor_rms']:.3f} / {v['q_ref']:.1f} / {v['q_own']:.1f} / {aen}")
        outcome = f"{'lifts' if row['lifts'] else 'drops'}, {row['final_height']:.3f} m"
        lines.append(f"| {row['steps'] // 1000}k | {outcome} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path, help="a run folder with snapshots/ (a study seed)")
    p.add_argument("--reference", type=int, required=True, help="the snapshot (steps) that holds the lift")
    p.add_argument("--steps", type=int, nargs="*", help="snapshots to read (default: all)")
    p.add_argument("--start", type=int, default=None, help="a judge's perturbed start (default: the nominal start)")
    p.add_argument("--physics", choices=("reference", "fast"), default=None, help="default: the run's")
    p.add_argument("--out", type=Path, help="write the table here (markdown) and its numbers beside it (.json)")
    args = p.parse_args(argv)
    th.set_num_threads(1)
    result = profile(args.run, args.reference, args.steps, args.start, args.physics)
    given = argv if argv is not None else sys.argv[1:]
    text = format_table(result, "python benchmarks/unlearning_profile.py " + shlex.join(str(a) for a in given))
    print(text)
    if args.out is not None:
        write_table_and_record(args.out, text, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
