#!/usr/bin/env bash
# Issue 36's screen and study: fresh-judge every snapshot as it appears, the EMA runs with both actors (average = the
# option, online = the same run without it). Order: what the targets need first: the average actor's 50k (the final
# checkpoint), then 20k, 30k, 40k (the budgets of the best-so-far rows), then 25k, 35k, 45k, then 10k and 15k (the
# best/ a user has at 20k can be one of them); then the same for the online actor. Verdicts cache beside each
# snapshot; a verdict being made is locked (a folder .judging_<actor>), so two loops can share the cores:
#   STUDY_WORKTREE=../ema_wt STUDY_OUT=../sb3_aen_steady nice -n 5 bash docs/results/steadiness/judge_loop.sh
#   JUDGE_SEEDS=desc STUDY_WORKTREE=../ema_wt STUDY_OUT=../sb3_aen_steady nice -n 5 bash docs/results/steadiness/judge_loop.sh
# Settings: JUDGE_STEPS, JUDGE_ACTORS ("average online"), JUDGE_RUNS (run folders), JUDGE_SEEDS (asc or desc).
wt=$(cd "${STUDY_WORKTREE:?a worktree at ccbaeb8 or later (fresh_judge.py --actor)}" && pwd)
py=${STUDY_PYTHON:-$PWD/.venv/bin/python}
export PYTHONPATH=$wt MUJOCO_GL=osmesa NUMBA_CACHE_DIR=${NUMBA_CACHE_DIR:-$PWD/.numba_cache}
cd "${STUDY_OUT:-../sb3_aen_steady}"
judge=$wt/benchmarks/fresh_judge.py
steps_order=${JUDGE_STEPS:-50000 20000 30000 40000 25000 35000 45000 10000 15000}
actors=${JUDGE_ACTORS:-average online}
runs=${JUDGE_RUNS:-aen_td3_localema aen_td3_localb512}
sort_seeds="sort -V"; [ "${JUDGE_SEEDS:-asc}" = desc ] && sort_seeds="sort -rV"
held=""
trap 'for lock in $held; do rmdir "$lock" 2>/dev/null; done' EXIT
while true; do
  did=0
  for actor in $actors; do
    rec=judge_fresh.json; [ "$actor" = online ] && rec=judge_fresh_online.json
    for steps in $steps_order; do
      for run in $runs; do
        [ "$actor" = online ] && [ "$run" != aen_td3_localema ] && continue  # the online actor: the EMA runs only
        for seed in $(ls -d "$run"/aen_td3_seed* 2>/dev/null | $sort_seeds); do
          snap=$seed/snapshots/$steps
          [ -f "$snap/run.json" ] && [ ! -f "$snap/$rec" ] || continue
          mkdir "$snap/.judging_$actor" 2>/dev/null || continue  # the other loop is judging it
          held="$held $snap/.judging_$actor"
          echo "$(date +%T) judging $snap ($actor)"
          taskset -c 0,1 $py $judge "$snap" --early-exit --actor $actor | sed -n 1p  # sed reads to the end: no broken pipe
          rmdir "$snap/.judging_$actor"
          did=1
          continue 5  # start over: a new, more urgent snapshot may have appeared
        done
      done
    done
  done
  [ "$did" = 1 ] || sleep 120
done
