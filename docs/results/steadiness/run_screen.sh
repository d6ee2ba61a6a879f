#!/usr/bin/env bash
# Issue 36 item 2's screen: the study's settings (run_local.sh: local actors, fast physics, perturbed starts, 50k
# steps) with snapshots and evaluations every 5k, one option per tag, seeds 0-2, from worktrees pinned at the
# commits that add each option (training arithmetic otherwise the study's):
#   git worktree add ../steady_wt 35345b7   # batch 512 (an existing hyperparameter; bench_learning's --set fix)
#   git worktree add ../ema_wt ccbaeb8      # actor_average_rate (and the judges' --actor online)
#   STUDY_WORKTREE=../steady_wt STUDY_OUT=../sb3_aen_steady taskset -c 0 bash docs/results/steadiness/run_screen.sh \
#       --seeds 0-2 --set batch_size=512 --tag localb512
#   STUDY_WORKTREE=../ema_wt STUDY_OUT=../sb3_aen_steady taskset -c 1 bash docs/results/steadiness/run_screen.sh \
#       --seeds 0-2 --set actor_average_rate=0.0005 --tag localema
# Resume: the same command. Then judge every snapshot from 20k on (judge_loop.sh, the EMA runs with both actors:
# online is the same run without the option, i.e. the baseline) and tabulate (benchmarks/steadiness_screen.py).
set -euo pipefail
exec bash "$(dirname "$0")/../study_local/run_local.sh" --algos aen_td3 --eval-freq 5000 --snapshot-freq 5000 "$@"
