#!/usr/bin/env bash
# Issue 37 item 2: how few demonstrations does the lift need? The local-actor study's settings (run_local.sh: fast
# physics, perturbed starts, 50k steps, snapshots every 10k) with the scripted warm-up replaced by N recorded
# episodes of the scripted lift (docs/results/demos/lift10: 10 episodes, N(0, 0.1) noise as the warm-up had,
# recorded once with `sb3-aen record docs/results/demos/lift10 --policy scripted --episodes 10 --noise-std 0.1
# --seed 0`), pre-filled into every replay buffer; training starts at once (learning_starts=0: the buffer at the
# first gradient step holds the demonstrations, as today's holds the warm-up's 2,000 scripted steps).
# From a worktree pinned at a commit with --demos (bd73063 or later; its learners' arithmetic is the study's):
#   git worktree add ../demos_wt <commit>
#   STUDY_WORKTREE=../demos_wt STUDY_OUT=../sb3_aen_demos taskset -c 0 bash docs/results/demos/run_demos.sh 10 --seeds 0-2
#   (then 3 and 1 instead of 10). Resume: the same command. Judge: benchmarks/judge_snapshots.py or fresh_judge.py.
set -euo pipefail
episodes=${1:?how many demonstration episodes: 10, 3 or 1}
shift
data=$(cd "$(dirname "$0")" && pwd)/lift10
exec bash "$(dirname "$0")/../study_local/run_local.sh" --algos aen_td3 \
  --set "demos=$data" "demo_episodes=$episodes" warmup_policy=none learning_starts=0 --tag "demos$episodes" "$@"
