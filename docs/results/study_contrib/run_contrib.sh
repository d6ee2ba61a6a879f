#!/usr/bin/env bash
# Issue 29 part 2: the AEN algorithms side by side on the lift, 3 seeds each at 50k: AEN-TQC and AEN-CrossQ beside
# AEN-TD3 and AEN-SAC, with the actor view that wins issue 25's study (local: each actor reads its whole observation),
# on run_study.sh's settings (fast physics, init_noise 1.0, evaluations every 2k, snapshots every 10k), judged like
# the study (bench_learning.py --report --judge-physics reference --judge-starts 20). From a worktree pinned at the
# commit that adds them (a later one with the same arithmetic is fine: check_same_result.py):
#   git worktree add ../contrib_wt <commit>
#   STUDY_WORKTREE=../contrib_wt STUDY_OUT=../sb3_aen_contrib taskset -c 0 bash docs/results/study_contrib/run_contrib.sh --algos aen_tqc --seeds 0-2
# Budget (gradient-step cost per agent, one thread, lift sizes, issue 29's helper measurement: AEN-TD3 ~6-13 ms,
# AEN-SAC ~10 ms, AEN-CrossQ ~15 ms with its 256-unit critics at policy_delay 3, AEN-TQC ~22 ms; two agents a step,
# plus ~5 ms of fast physics): roughly 18 / 25 / 30 / 45 min a seed on an idle core, ~6 core-hours for 4 x 3 seeds.
# AEN-SAC's preset is untuned (issue 29 asks to tune it first). Resume: the same command (--resume).
set -euo pipefail
exec bash "$(dirname "$0")/../study_fast/run_study.sh" actor_view=local --tag local "$@"
