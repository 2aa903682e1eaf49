#!/usr/bin/env bash
# Push-T on the ground-truth state at CPU scale: VQ-BeT, the Push-T CPU row (3 layers x 96, windows of 5 and chunks
# of 5) at 6,000 prior steps (the old default) and 24,000 (the new `pusht` default), on 100 expert demos (seed 0,
# 64 px: the store of ../cpu-pusht and ../cpu-pusht40, 14,298 frames); 50 rollouts per evaluation seed with codes
# sampled (temperature 1, the default) and argmax (--set temperature=0). Each step is skipped when its output exists.
set -euo pipefail
OUT=${OUT:-/work/exp/pusht}
EPS=${EPS:-50}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
mkdir -p "$OUT"
[ -d "$OUT/data64" ] || dynamo collect pusht --episodes 100 --image-size 64 --seed 0 --workers 1 --out "$OUT/data64"
ev() {  # POLICY TEMPERATURE SEED REPORT
  [ -f "$OUT/$4" ] || dynamo eval --policy "$OUT/$1" --episodes "$EPS" --seed "$3" --workers 2 --set temperature=$2 \
      --out "$OUT/$4" --no-progress
}
# env and preset from the store: pusht
[ -f "$OUT/vqbet_state/policy.json" ] || dynamo train-policy --data "$OUT/data64" --encoder state --policy vqbet \
    --steps 6000 --out "$OUT/vqbet_state" --no-progress
ev vqbet_state 1 0 eval_vqbet_state_t1.json
ev vqbet_state 0 0 eval_vqbet_state_t0.json
[ -f "$OUT/vqbet_state_24k/policy.json" ] || dynamo train-policy --data "$OUT/data64" --encoder state --policy vqbet \
    --out "$OUT/vqbet_state_24k" --no-progress                 # the default: 24,000 prior steps
ev vqbet_state_24k 1 0 eval_vqbet_state_24k_t1.json
ev vqbet_state_24k 1 1 eval_vqbet_state_24k_t1_s1.json
ev vqbet_state_24k 1 2 eval_vqbet_state_24k_t1_s2.json
ev vqbet_state_24k 0 0 eval_vqbet_state_24k_t0.json
for p in vqbet_state vqbet_state_24k; do python benchmarks/vqbet_errors.py "$OUT/$p" "$OUT/data64"; done
