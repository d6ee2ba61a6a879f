#!/usr/bin/env bash
# Judge the study (issue 14) from the checkout, one core, and rebuild its tables from the committed record:
#   STUDY_OUT=../sb3_aen_study4 taskset -c 0 bash docs/results/study_fast/judge_study.sh
# 1. every final checkpoint in the study folder on the reference physics, nominal start + perturbed starts 0-19
#    (judgements are cached next to each checkpoint, so a rerun only judges what is new);
# 2. the study folder's runs (logs, judgements, AEN errors; no weights) copied into docs/results/study_fast/;
# 3. the tables and figures rebuilt from that record, so they cover every seed ever judged even when the study
#    folder holds only some of them (session 7's machine had lost seeds 0-7's folders; their record remained);
# 4. with SNAPSHOTS=1, the snapshots (the sample-efficiency table) of the seeds the study folder still holds.
# The checkout's judge replays the pinned study worktree's bit for bit (checked on AEN-TD3 seed 2's 21 episodes:
# identical height trajectories; the checkout adds handle-force fields).
set -euo pipefail
out=${STUDY_OUT:-../sb3_aen_study4}
record=docs/results/study_fast
python=${STUDY_PYTHON:-.venv/bin/python}
export MUJOCO_GL=${MUJOCO_GL:-osmesa} NUMBA_CACHE_DIR=${NUMBA_CACHE_DIR:-$PWD/.numba_cache}
judge=(--judge-physics reference --judge-starts 20)
main=(--algos aen_td3 td3 itd3 --seeds 0-9)
paper=(--algos aen_td3 td3 --seeds 0-2 --tag paper)
gap=(--algos aen_td3 --seeds 0-2 --tag gap)   # the gap-term variant (run_gap.sh)
for study in main paper gap; do
  declare -n which=$study
  "$python" benchmarks/bench_learning.py --report "${which[@]}" --out "$out" "${judge[@]}" > /dev/null
done
bash benchmarks/collect_study_logs.sh "$out" "$record" --runs-only
for study in main paper gap; do
  declare -n which=$study
  "$python" benchmarks/bench_learning.py --report "${which[@]}" --out "$record" "${judge[@]}"
done
if [ "${SNAPSHOTS:-0}" = 1 ]; then
  "$python" benchmarks/judge_snapshots.py --out "$out" "${main[@]}"
  "$python" benchmarks/judge_snapshots.py --out "$out" "${paper[@]}"
  cp "$out"/sample_efficiency* "$record"/
fi
