#!/usr/bin/env bash
# The gap-term variant of the study (session 7): AEN-TD3 with env_kwargs.gap_weight=0.5, otherwise run_study.sh's
# settings, from a worktree pinned at ba03029 (the commit that adds gap_weight; the physics is 84c7d45's).
#   git worktree add ../gap_wt ba03029
#   STUDY_WORKTREE=../gap_wt STUDY_OUT=../sb3_aen_study4 taskset -c 0 bash docs/results/study_fast/run_gap.sh --seeds 0
# gap_weight goes first: run_study.sh's --set list continues with it (a second --set would replace the first).
set -euo pipefail
exec bash "$(dirname "$0")/run_study.sh" env_kwargs.gap_weight=0.5 --algos aen_td3 --seeds 0-2 --tag gap "$@"
