#!/usr/bin/env bash
# Issue 37 item 3: the paper's recipe, run to where it can learn. No demonstrations and no scripted warm-up
# (warmup_policy=none: 2,000 warm-up steps of N(0, 0.1) around zero), no behaviour cloning (actor_bc_weight=null),
# local actors, the study's env (fast physics, perturbed starts); one sample-efficiency tool per tag:
#   plain     the paper's recipe as above
#   n3        n-step returns, n_steps=3 (the AEN buffer's n-step bookkeeping, tests/test_n_step.py)
# AEN-TD3 variants train with the compiled step (compile_update=true: the same math at float tolerance, ~1.2x the
# team loop, issue 38 item 4); ln and crossq eagerly (the compiled step refuses both by name).
#   gs2       two gradient steps per env step with the compiled step (gradient_steps=2, compile_update=true)
#   ln        critic layer normalisation (policy_kwargs critic_layer_norm=True; eager: the compiled step refuses it)
#   crossq    AEN-CrossQ (--algo aen_crossq) with the same exploration settings
# From a worktree pinned at a commit with n_steps for the AEN (6498c8a or later):
#   git worktree add ../scratch_wt <commit>
#   STUDY_WORKTREE=../scratch_wt STUDY_OUT=../sb3_aen_scratch taskset -c 0 bash docs/results/from_scratch/run_screen.sh n3 --seeds 0-1
# Resume: the same command. Budget and plan: README.md here.
set -euo pipefail
variant=${1:?a variant: plain, n3, gs2, ln or crossq}
shift
common=(warmup_policy=none actor_bc_weight=null)
algo=aen_td3
case "$variant" in
  plain) extra=(compile_update=true) ;;
  n3) extra=(n_steps=3 compile_update=true) ;;
  gs2) extra=(gradient_steps=2 compile_update=true) ;;
  ln) extra=("policy_kwargs=dict(net_arch=[128, 128], critic_layer_norm=True)") ;;
  crossq) extra=(); algo=aen_crossq ;;
  *) echo "unknown variant $variant" >&2; exit 2 ;;
esac
exec bash "$(dirname "$0")/../study_local/run_local.sh" --algos "$algo" --timesteps 100000 \
  --set "${common[@]}" "${extra[@]}" --tag "scratch_$variant" "$@"
