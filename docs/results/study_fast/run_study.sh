#!/usr/bin/env bash
# The fast-physics study (issue 14), run from a worktree pinned at 84c7d45 so later edits never change it halfway.
#   git worktree add ../study_wt2 84c7d45
#   STUDY_WORKTREE=../study_wt2 STUDY_OUT=../sb3_aen_study4 taskset -c 1 bash docs/results/study_fast/run_study.sh
# Resume: the same command (--resume keeps finished seeds and continues interrupted ones).
set -euo pipefail
here=$(pwd)
wt=$(cd "${STUDY_WORKTREE:?a git worktree at commit 84c7d45}" && pwd)
out=$(mkdir -p "${STUDY_OUT:-../sb3_aen_study4}" && cd "${STUDY_OUT:-../sb3_aen_study4}" && pwd)
python=${STUDY_PYTHON:-$here/.venv/bin/python}
cd "$wt"
export PYTHONPATH="$wt" MUJOCO_GL=osmesa NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-$here/.numba_cache}"
exec "$python" benchmarks/bench_learning.py --algos aen_td3 td3 itd3 --seeds 0-9 --jobs 1 \
  --timesteps 50000 --eval-freq 2000 --snapshot-freq 10000 --out "$out" --resume \
  --set env_kwargs.physics=fast env_kwargs.init_noise=1.0 "$@"
