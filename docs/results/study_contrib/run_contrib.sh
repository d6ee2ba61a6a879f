#!/usr/bin/env bash
# Issue 29 part 2: the AEN algorithms side by side on the lift, 3 seeds each at 50k: AEN-TQC and AEN-CrossQ beside
# AEN-TD3 and AEN-SAC, with the actor view that wins issue 25's study (local: each actor reads its whole observation),
# on run_study.sh's settings (fast physics, init_noise 1.0, evaluations every 2k, snapshots every 10k), judged like
# the study (bench_learning.py --report --judge-physics reference --judge-starts 20). From a worktree pinned at the
# commit that adds them (a later one with the same arithmetic is fine: check_same_result.py):
#   git worktree add ../contrib_wt <commit>
#   STUDY_WORKTREE=../contrib_wt STUDY_OUT=../sb3_aen_contrib taskset -c 0 bash docs/results/study_contrib/run_contrib.sh --algos aen_tqc --seeds 0-2
# Budget (team gradient step on the lift, benchmarks/bench_algorithm_step.py, session 13: AEN-TD3 11.5 ms, AEN-SAC 20.5,
# AEN-TQC 38.7, AEN-CrossQ 50.1; plus ~13 ms of env step and rollout): roughly 20 / 28 / 45 / 55 min a seed on a core
# of session 13's machine, ~6.4 core-hours for AEN-SAC, AEN-TQC and AEN-CrossQ x 3 seeds (AEN-TD3's rows are issue
# 25's seeds 0-2, docs/results/study_local/, the same settings). Session 13 ran AEN-SAC from a worktree at f15ab65
# (its preset's entropy start, auto_0.01) and AEN-TQC / AEN-CrossQ from 5368be6 (the same start for them).
# Resume: the same command (--resume).
set -euo pipefail
exec bash "$(dirname "$0")/../study_fast/run_study.sh" actor_view=local --tag local "$@"
