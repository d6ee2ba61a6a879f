#!/usr/bin/env bash
# Copy a study's logs and tables (no checkpoints, buffers, TensorBoard or snapshots; the snapshots' judgements are
# summarized in sample_efficiency*) into the repository:
#   bash benchmarks/collect_study_logs.sh ../sb3_aen_study4 docs/results/study_fast
set -euo pipefail
src=${1:?study folder}; dst=${2:?destination}
cd "$src"
find . -maxdepth 3 -type f \( -name run.json -o -name config.json -o -name config.yml -o -name episodes.csv \
  -o -name evaluations.csv -o -name evaluations.json -o -name 'evaluation*.json' -o -name 'learning_table*' \
  -o -name 'seeds_*.json' -o -name 'sample_efficiency*' -o -name 'learning_curves*.png' \) -not -path '*/best/*' -not -path '*/snapshots/*' -print0 |
while IFS= read -r -d '' f; do mkdir -p "$OLDPWD/$dst/$(dirname "$f")"; cp "$f" "$OLDPWD/$dst/$f"; done
# The copies name folders next to the checkout (the study, its pinned worktree) by this machine's absolute paths:
# write them relative to the checkout instead (../sb3_aen_study4, ../study_wt2).
parent=$(cd "$OLDPWD/.." && pwd)
grep -rlF "$parent/" "$OLDPWD/$dst" --include='*.json' --include='*.csv' --include='*.yml' --include='*.md' |
while IFS= read -r f; do sed -i "s#$parent/#../#g" "$f"; done
