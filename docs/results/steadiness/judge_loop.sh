#!/usr/bin/env bash
# Issue 36 item 2's screen: fresh-judge every snapshot from 20k on as it appears (10k multiples first), the EMA runs
# with both actors (average = the option, online = the same run without it); last the 10k and 15k snapshots, which the
# best/ a user has at 20k can be (steadiness_screen.py's best-so-far rows). Verdicts cache beside each snapshot.
#   STUDY_WORKTREE=../ema_wt STUDY_OUT=../sb3_aen_steady nice -n 5 bash docs/results/steadiness/judge_loop.sh
wt=$(cd "${STUDY_WORKTREE:?a worktree at ccbaeb8 or later (fresh_judge.py --actor)}" && pwd)
py=${STUDY_PYTHON:-$PWD/.venv/bin/python}
export PYTHONPATH=$wt MUJOCO_GL=osmesa NUMBA_CACHE_DIR=${NUMBA_CACHE_DIR:-$PWD/.numba_cache}
cd "${STUDY_OUT:-../sb3_aen_steady}"
judge=$wt/benchmarks/fresh_judge.py
while true; do
  did=0
  for pass in 10 5 early; do
    for snap in $(ls -d aen_td3_local*/aen_td3_seed*/snapshots/* 2>/dev/null | sort -t/ -k4 -n); do
      steps=$(basename "$snap")
      case "$pass" in
        early) { [ "$steps" -ge 10000 ] && [ "$steps" -lt 20000 ]; } || continue ;;
        *) [ "$steps" -ge 20000 ] && [ $((steps % (pass * 1000))) -eq 0 ] || continue ;;
      esac
      [ -f "$snap/run.json" ] || continue
      actors="average"
      case "$snap" in *localema*) actors="average online";; esac
      for actor in $actors; do
        rec=judge_fresh.json; [ "$actor" = online ] && rec=judge_fresh_online.json
        [ -f "$snap/$rec" ] && continue
        echo "$(date +%T) judging $snap ($actor)"
        taskset -c 0,1 $py $judge "$snap" --early-exit --actor $actor | sed -n 1p  # sed reads to the end: no broken pipe
        did=1
      done
    done
  done
  [ "$did" = 1 ] || sleep 120
done
