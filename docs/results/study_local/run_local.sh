#!/usr/bin/env bash
# Issue 25: the study's settings (run_study.sh: fast physics, init_noise 1.0, 50k steps, evaluations every 2k,
# snapshots every 10k) with actors that read the agent's whole observation x (actor_view=local), from a worktree
# pinned at 8db6cce (the commit that adds actor_view; the physics and the learners are otherwise 84c7d45's).
#   git worktree add ../local_wt 8db6cce
# Or a later commit with the same arithmetic: `check_same_result.py --cases lift_study_preset` gives 8db6cce's
# fingerprints from session 9's faster gradient step on (issue 26, ~1.15x the rate), so seeds 3 on may run there.
#   STUDY_WORKTREE=../local_wt STUDY_OUT=../sb3_aen_study5 taskset -c 0 bash docs/results/study_local/run_local.sh --algos aen_td3 --seeds 0-2
# Resume: the same command. actor_view goes first: run_study.sh's --set list continues with it.
set -euo pipefail
exec bash "$(dirname "$0")/../study_fast/run_study.sh" actor_view=local --tag local "$@"
