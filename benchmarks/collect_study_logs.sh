#!/usr/bin/env bash
# Copy a study's logs and tables (no checkpoints, buffers, TensorBoard or snapshots; the snapshots' judgements are
# summarized in sample_efficiency*) into the repository:
#   bash benchmarks/collect_study_logs.sh ../sb3_aen_study4 docs/results/study_fast [--runs-only]
# The copy is a record the report reads without the weights (bench_learning.py --report --out DESTINATION): each
# run's logs, its cached judgements and AEN error. --runs-only copies the runs and leaves the destination's tables
# alone (a study folder that holds only some of the seeds would otherwise replace tables made from all of them).
set -euo pipefail
src=${1:?study folder}; dst=${2:?destination}; tables=(-o -name 'seeds_*.json' -o -name 'learning_table*' -o -name 'sample_efficiency*' -o -name 'learning_curves*.png')
if [ "${3:-}" = --runs-only ]; then tables=(); elif [ -n "${3:-}" ]; then echo "unknown option: $3" >&2; exit 2; fi
here=$PWD; dst=$(mkdir -p "$dst" && cd "$dst" && pwd)  # absolute: the copy runs from inside the study folder
cd "$src"
find . -maxdepth 3 -type f \( -name run.json -o -name config.json -o -name config.yml -o -name episodes.csv \
  -o -name evaluations.csv -o -name evaluations.json -o -name 'evaluation*.json' -o -name aen_error.json \
  "${tables[@]}" \) -not -path '*/best/*' -not -path '*/snapshots/*' -print0 |
while IFS= read -r -d '' f; do mkdir -p "$dst/$(dirname "$f")"; cp "$f" "$dst/$f"; done
# The copies name folders next to the checkout (the study, its pinned worktree) by this machine's absolute paths:
# write them relative to the checkout instead (../sb3_aen_study4, ../study_wt2).
parent=$(cd "$here/.." && pwd)
{ grep -rlF "$parent/" "$dst" --include='*.json' --include='*.csv' --include='*.yml' --include='*.md' || true; } |
while IFS= read -r f; do sed -i "s#$parent/#../#g" "$f"; done
