#!/usr/bin/env bash
# The paper's recipe next to ours (issue 14 item 3): no scripted warm-up, no BC term, SB3's uniform warm-up.
# Same variables as run_study.sh:
#   STUDY_WORKTREE=../study_wt2 STUDY_OUT=../sb3_aen_study4 taskset -c 1 bash docs/results/study_fast/run_paper.sh
set -euo pipefail
here=$(pwd)
wt=$(cd "${STUDY_WORKTREE:?a git worktree at commit 84c7d45}" && pwd)
out=$(mkdir -p "${STUDY_OUT:-../sb3_aen_study4}" && cd "${STUDY_OUT:-../sb3_aen_study4}" && pwd)
python=${STUDY_PYTHON:-$here/.venv/bin/python}
cd "$wt"
export PYTHONPATH="$wt" MUJOCO_GL=osmesa NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-$here/.numba_cache}"
exec "$python" benchmarks/bench_learning.py --algos aen_td3 td3 --seeds 0-2 --jobs 1 \
  --timesteps 50000 --eval-freq 2000 --snapshot-freq 10000 --out "$out" --resume --tag paper \
  --set env_kwargs.physics=fast env_kwargs.init_noise=1.0 warmup_policy=none actor_bc_weight=0 \
        warmup_action_std=null actor_init_scale=null "$@"
