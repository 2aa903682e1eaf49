#!/usr/bin/env bash
# Block Pushing on the ground-truth state at CPU scale: VQ-BeT and kNN on 100 oracle demos (seed 0, both views at
# 64 px so the same store serves the pixel column), 50 evaluation rollouts (eval seed 0). Each step is skipped
# when its output exists. Variants: NAME=a (the Push-T CPU row: obs 3, chunks of 5), NAME=b (Table 11's Block
# Pushing windows: obs 3, one action a step).
set -euo pipefail
OUT=${OUT:-/work/exp/blockpush}
EPS=${EPS:-50}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
mkdir -p "$OUT"
[ -d "$OUT/data64" ] || dynamo collect blockpush --episodes 100 --image-size 64 --seed 0 --workers 1 --out "$OUT/data64"
run() {  # NAME POLICY ARGS...
  local name=$1; shift
  [ -f "$OUT/$name/policy.json" ] || dynamo train-policy --data "$OUT/data64" --encoder state --env blockpush "$@" \
      --out "$OUT/$name" --no-progress
  [ -f "$OUT/eval_$name.summary.json" ] || dynamo eval --policy "$OUT/$name" --env blockpush --episodes "$EPS" \
      --workers 1 --out "$OUT/eval_$name.json" --no-progress --json | tail -1 > "$OUT/eval_$name.summary.json"
}
run knn_state --policy knn                                                   # kNN defaults: k = 5, chunks of 8
EPS=20 run knn1_h8 --policy knn --set k=1 --set pred_horizon=8 --set action_horizon=8
EPS=20 run knn1_h1 --policy knn --set k=1 --set pred_horizon=1 --set action_horizon=1
run vqbet_state_a --policy vqbet --preset pusht-state --set obs_horizon=3 --steps 6000
run vqbet_state_b --policy vqbet --preset pusht-state --set obs_horizon=3 --set pred_horizon=1 --set action_horizon=1 --steps 6000

# --- 1,000 oracle demos (the paper's count; seed 0, so its first 100 are the store above; 636 s with one worker)
[ -d "$OUT/data1000" ] || dynamo collect blockpush --episodes 1000 --image-size 64 --seed 0 --workers 1 --out "$OUT/data1000"
run1000() {  # NAME TEMPERATURES ARGS...: train on data1000, evaluate at each VQ-BeT code-sampling temperature
  local name=$1 temps=$2; shift 2   # temps "-": no --set (kNN), report eval_NAME.json
  [ -f "$OUT/$name/policy.json" ] || dynamo train-policy --data "$OUT/data1000" --encoder state --env blockpush "$@" \
      --out "$OUT/$name" --no-progress
  for t in $temps; do
    local report="$OUT/eval_${name}_t$t.json" set=(--set "temperature=$t")
    [ "$t" = "-" ] && report="$OUT/eval_$name.json" && set=()
    [ -f "$report" ] || dynamo eval --policy "$OUT/$name" --env blockpush --episodes "$EPS" --workers 1 "${set[@]}" \
        --out "$report" --no-progress
  done
}
run1000 knn1_h8_1000 - --policy knn --set k=1 --set pred_horizon=8 --set action_horizon=8
run1000 vqbet_b_1000 "0 1" --policy vqbet --preset pusht-state --set obs_horizon=3 --set pred_horizon=1 --set action_horizon=1 --steps 12000
run1000 vqbet_b_1000_24k "0 1" --policy vqbet --preset pusht-state --set obs_horizon=3 --set pred_horizon=1 --set action_horizon=1 --steps 24000
for s in 1 2; do   # two more evaluation seeds of the chosen row (now the `blockpush` default, argmax codes)
  [ -f "$OUT/eval_vqbet_b_1000_24k_t0_s$s.json" ] || dynamo eval --policy "$OUT/vqbet_b_1000_24k" --env blockpush \
      --episodes "$EPS" --seed $s --workers 1 --set temperature=0 --out "$OUT/eval_vqbet_b_1000_24k_t0_s$s.json" --no-progress
done
python benchmarks/vqbet_errors.py "$OUT/vqbet_b_1000" "$OUT/data1000" --episodes 0-99
python benchmarks/vqbet_errors.py "$OUT/vqbet_b_1000_24k" "$OUT/data1000" --episodes 0-99
