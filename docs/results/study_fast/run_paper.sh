#!/usr/bin/env bash
# The paper's recipe next to ours (issue 14 item 3): no scripted warm-up, no BC term, SB3's uniform warm-up.
cd /work/study_wt2
export PYTHONPATH=/work/study_wt2 MUJOCO_GL=osmesa NUMBA_CACHE_DIR=/work/main/.numba_cache
exec /work/main/.venv/bin/python benchmarks/bench_learning.py --algos aen_td3 td3 --seeds 0-2 --jobs 1 \
  --timesteps 50000 --eval-freq 2000 --snapshot-freq 10000 --out /work/sb3_aen_study4 --resume --tag paper \
  --set env_kwargs.physics=fast env_kwargs.init_noise=1.0 warmup_policy=none actor_bc_weight=0 \
        warmup_action_std=null actor_init_scale=null
