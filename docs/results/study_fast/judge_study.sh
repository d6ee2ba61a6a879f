#!/usr/bin/env bash
# Judge the study (issue 14) from the checkout, one core: every final checkpoint and every snapshot on the
# reference physics, nominal start + perturbed starts 0-19 (judgements are cached next to each checkpoint, so a
# rerun only judges what is new), then copy the logs and tables into docs/results/study_fast/.
#   STUDY_OUT=../sb3_aen_study4 taskset -c 0 bash docs/results/study_fast/judge_study.sh
# The checkout's judge replays the pinned study worktree's bit for bit (checked on AEN-TD3 seed 2's 21 episodes:
# identical height trajectories; the checkout adds handle-force fields).
set -euo pipefail
out=${STUDY_OUT:-../sb3_aen_study4}
python=${STUDY_PYTHON:-.venv/bin/python}
export MUJOCO_GL=${MUJOCO_GL:-osmesa} NUMBA_CACHE_DIR=${NUMBA_CACHE_DIR:-$PWD/.numba_cache}
judge=(--judge-physics reference --judge-starts 20)
"$python" benchmarks/bench_learning.py --report --algos aen_td3 td3 itd3 --seeds 0-9 --out "$out" "${judge[@]}"
"$python" benchmarks/bench_learning.py --report --algos aen_td3 td3 --seeds 0-2 --tag paper --out "$out" "${judge[@]}"
"$python" benchmarks/judge_snapshots.py --out "$out" --algos aen_td3 td3 itd3 --seeds 0-9
"$python" benchmarks/judge_snapshots.py --out "$out" --algos aen_td3 td3 --seeds 0-2 --tag paper
bash benchmarks/collect_study_logs.sh "$out" docs/results/study_fast
