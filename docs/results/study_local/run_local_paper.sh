#!/usr/bin/env bash
# The paper's recipe (run_paper.sh: no scripted warm-up, no BC term, SB3's uniform warm-up) with local actors,
# AEN-TD3 seeds 0-2 (issue 25 item 3), from the same worktree as run_local.sh:
#   STUDY_WORKTREE=../local_wt STUDY_OUT=../sb3_aen_study5 taskset -c 1 bash docs/results/study_local/run_local_paper.sh
set -euo pipefail
exec bash "$(dirname "$0")/../study_fast/run_paper.sh" actor_view=local --algos aen_td3 --tag localpaper "$@"
