#!/usr/bin/env bash
# as run (2026-12-21, 05:5x): row b with sequential code selection (secondary told the primary), on the DART store and on 8 orders + DART
set -euo pipefail; cd /work/main; OUT=/work/exp/kitchen; export OMP_NUM_THREADS=2
B=(--policy vqbet --preset pusht-state --set obs_horizon=10 --set pred_horizon=1 --set action_horizon=1 --steps 6000 --set sequential_codes=true)
for D in n01 o8n01; do
  [ -f "$OUT/vqbet_state_b_${D}_seq/policy.json" ] || dynamo train-policy --data "$OUT/data100s_${D}" --encoder state \
      --env kitchen "${B[@]}" --out "$OUT/vqbet_state_b_${D}_seq" --no-progress
  dynamo eval --policy "$OUT/vqbet_state_b_${D}_seq" --env kitchen --episodes 50 --seed 0 --workers 2 --set temperature=0 \
      --out "$OUT/eval_vqbet_state_b_${D}_seq_t0_s0.json" --no-progress
done
