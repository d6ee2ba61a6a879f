#!/usr/bin/env bash
# The fast-physics study (issue 14), pinned at this worktree's commit. Resume with the same command.
cd /work/study_wt2
export PYTHONPATH=/work/study_wt2 MUJOCO_GL=osmesa NUMBA_CACHE_DIR=/work/main/.numba_cache
exec /work/main/.venv/bin/python benchmarks/bench_learning.py --algos aen_td3 td3 itd3 --seeds 0-9 --jobs 1 \
  --timesteps 50000 --eval-freq 2000 --snapshot-freq 10000 --out /work/sb3_aen_study4 --resume \
  --set env_kwargs.physics=fast env_kwargs.init_noise=1.0
