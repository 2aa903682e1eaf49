#!/usr/bin/env bash
# The session's last jobs as a two-core queue (2026-12-21): start it once per core. Each worker takes the next job
# of JOBS that no other has claimed (mkdir claims/NAME); a job whose output exists is skipped.
# - head_*: the head-or-embedding check of probe_state.py: the `pusht` VQ-BeT at 6,000 prior steps (the state
#   preset's input noise 0.05) with --encoder state on the true state and on the probe-state stores, held-out error
#   on demos 100-119. - kitchen_s*: the second pretraining seed's other evaluation seeds (run_pretrainseed.sh).
set -uo pipefail
OUT=${OUT:-/work/exp/pusht}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
HERE=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$OUT/claims" "$OUT/pst_heads"
JOBS=(head_random_agent head_dynamo40_agent head_true kitchen_s1 kitchen_s2 head_random_all head_dynamo40_all)
head() {  # NAME TRAIN HELDOUT
  local P=$OUT/pst_heads/$1
  [ -f "$P/policy.json" ] || dynamo train-policy --data "$2" --encoder state --policy vqbet --steps 6000 --out "$P" \
      --no-progress
  [ -f "$OUT/pst_heads/offline_$1/report.json" ] || dynamo eval-offline --policy "$P" --data "$3" --holdout 20 \
      --out "$OUT/pst_heads/offline_$1" --no-plots --no-progress
}
for j in "${JOBS[@]}"; do
  mkdir "$OUT/claims/$j" 2>/dev/null || continue
  echo "$j start $(date +%T)"
  case $j in
    head_true) head true "$OUT/data64" "$OUT/data120" ;;
    head_*) n=${j#head_}; head "$n" "$OUT/pst_$n/train" "$OUT/pst_$n/heldout" ;;
    kitchen_s*) EVAL_SEEDS=${j#kitchen_s} bash "$HERE/../../kitchen-vqbet-cpu/run_pretrainseed.sh" ;;
  esac
  echo "$j end $(date +%T)"
done
