#!/usr/bin/env bash
# Issue 25's third screened variant: local actors (actor_view=local) and critics on the partner's observed action
# (critic_partner_action=observed, the AEN regressing on it: aen_objective=observed; the partner arm's actuated
# joints are x[7:10], read once per 0.25 s control step), otherwise run_local.sh's settings, from a worktree
# pinned at 76f055e (the commit that adds critic_partner_action).
#   git worktree add ../observed_wt 76f055e
#   STUDY_WORKTREE=../observed_wt STUDY_OUT=../sb3_aen_study5 taskset -c 0 bash docs/results/study_local/run_observed.sh --seeds 0-1
set -euo pipefail
exec bash "$(dirname "$0")/../study_fast/run_study.sh" actor_view=local critic_partner_action=observed \
  aen_objective=observed 'partner_action_observation=dict(indices=[7,8,9],dt=0.25)' \
  --algos aen_td3 --tag localobserved "$@"
