#!/usr/bin/env bash
# The kitchen state row at Push-T's and Block Pushing's prior budget: the `kitchen` default head (temperature 0.1)
# at 24,000 prior steps (4x the default) on the 100-demo DART store, 3 evaluation seeds x 50.
set -euo pipefail
cd /work/main
OUT=${OUT:-/work/exp/kitchen}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
D=$OUT/data100s_n01; P=vqbet_state_n01_24k
[ -d "$D" ] || dynamo collect kitchen --episodes 100 --image-size 64 --seed 0 --state-only --set action_noise=0.1 \
    --workers 1 --no-progress --out "$D"
[ -f "$OUT/$P/policy.json" ] || dynamo train-policy --data "$D" --encoder state --policy vqbet --env kitchen \
    --steps 24000 --out "$OUT/$P" --no-progress
for s in 0 1 2; do
  [ -f "$OUT/eval_${P}_s$s.json" ] || dynamo eval --policy "$OUT/$P" --env kitchen --episodes 50 --seed $s \
      --workers 1 --out "$OUT/eval_${P}_s$s.json" --no-progress
done
python benchmarks/vqbet_errors.py "$OUT/$P" "$D" > "$OUT/vqbet_errors_${P}.txt"
