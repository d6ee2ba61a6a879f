#!/usr/bin/env bash
# Judge issue 25's runs (local actors) from the checkout and rebuild their tables from the committed record:
#   STUDY_OUT=../sb3_aen_study5 taskset -c 0 bash docs/results/study_local/judge_local.sh
# As docs/results/study_fast/judge_study.sh: every final checkpoint on the reference physics, nominal start + perturbed
# starts 0-19 (cached next to each checkpoint); the runs' logs and judgements (no weights) copied into
# docs/results/study_local/; the tables rebuilt from that record. SEEDS=0-9 once the study's seeds exist
# (default 0-9: seeds not there yet are listed as missing); SNAPSHOTS=1 also judges the snapshots (sample efficiency).
set -euo pipefail
out=${STUDY_OUT:-../sb3_aen_study5}
record=docs/results/study_local
python=${STUDY_PYTHON:-.venv/bin/python}
seeds=${SEEDS:-0-9}
export MUJOCO_GL=${MUJOCO_GL:-osmesa} NUMBA_CACHE_DIR=${NUMBA_CACHE_DIR:-$PWD/.numba_cache}
judge=(--judge-physics reference --judge-starts 20)
local_=(--algos aen_td3 itd3 --seeds "$seeds" --tag local)            # run_local.sh
observed=(--algos aen_td3 --seeds 0-2 --tag localobserved)            # run_observed.sh
paper=(--algos aen_td3 --seeds 0-2 --tag localpaper)                  # run_local_paper.sh
for study in local_ observed paper; do
  declare -n which=$study
  "$python" benchmarks/bench_learning.py --report "${which[@]}" --out "$out" "${judge[@]}" > /dev/null || true
done
bash benchmarks/collect_study_logs.sh "$out" "$record" --runs-only
for study in local_ observed paper; do
  declare -n which=$study
  "$python" benchmarks/bench_learning.py --report "${which[@]}" --out "$record" "${judge[@]}" || true
done
if [ "${SNAPSHOTS:-0}" = 1 ]; then
  "$python" benchmarks/judge_snapshots.py --out "$out" "${local_[@]}"
  cp "$out"/sample_efficiency* "$record"/
fi
