#!/usr/bin/env bash
# The kitchen state row, regularised variants of the `kitchen` default head (6,000 prior steps, temperature 0.1) on
# the 100-demo DART store (the default budget of the time, 6,000 steps, pinned; a variant's steps=N wins), 3 evaluation seeds x 50: NAME and its --set overrides, as "name:key=value,key=value"
# (run_k24.sh collects the store first: collect kitchen --episodes 100 --set action_noise=0.1 --state-only).
set -euo pipefail
cd /work/main
OUT=${OUT:-/work/exp/kitchen}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
D=$OUT/data100s_n01
for V in "$@"; do
  name=${V%%:*}; sets=(); IFS=, read -ra kv <<< "${V#*:}"; for x in "${kv[@]}"; do sets+=(--set "$x"); done
  P=vqbet_state_n01_$name
  [ -f "$OUT/$P/policy.json" ] || dynamo train-policy --data "$D" --encoder state --policy vqbet --env kitchen --set steps=6000 \
      "${sets[@]}" --out "$OUT/$P" --no-progress
  for s in 0 1 2; do
    [ -f "$OUT/eval_${P}_s$s.json" ] || dynamo eval --policy "$OUT/$P" --env kitchen --episodes 50 --seed $s \
        --workers 1 --out "$OUT/eval_${P}_s$s.json" --no-progress
  done
  python benchmarks/vqbet_errors.py "$OUT/$P" "$D" > "$OUT/vqbet_errors_${P}.txt"
done
