#!/usr/bin/env bash
# The kitchen state row against the prior budget: the `kitchen` default head (temperature 0.1) at STEPS prior steps
# on the 100-demo DART store (collect --set action_noise=0.1), 3 evaluation seeds x 50. (run_k24.sh: 24,000 steps.)
set -euo pipefail
cd /work/main
OUT=${OUT:-/work/exp/kitchen}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
D=$OUT/data100s_n01
for ST in ${STEPS:-3000}; do
  P=vqbet_state_n01_s$ST
  [ -f "$OUT/$P/policy.json" ] || dynamo train-policy --data "$D" --encoder state --policy vqbet --env kitchen \
      --steps $ST --out "$OUT/$P" --no-progress
  for s in 0 1 2; do
    [ -f "$OUT/eval_${P}_s$s.json" ] || dynamo eval --policy "$OUT/$P" --env kitchen --episodes 50 --seed $s \
        --workers 1 --out "$OUT/eval_${P}_s$s.json" --no-progress
  done
  python benchmarks/vqbet_errors.py "$OUT/$P" "$D" > "$OUT/vqbet_errors_${P}.txt"
done
