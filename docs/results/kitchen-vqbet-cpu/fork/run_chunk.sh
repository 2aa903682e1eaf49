#!/usr/bin/env bash
# as run (2026-12-21, 06:5x): row b with 8-action chunks executed open loop (kNN's chunks), on the DART store
set -euo pipefail; cd /work/main; OUT=/work/exp/kitchen; export OMP_NUM_THREADS=2
B=(--policy vqbet --preset pusht-state --set obs_horizon=10 --set pred_horizon=8 --set action_horizon=8 --steps 6000)
[ -f "$OUT/vqbet_state_b_n01_c8/policy.json" ] || dynamo train-policy --data "$OUT/data100s_n01" --encoder state \
    --env kitchen "${B[@]}" --out "$OUT/vqbet_state_b_n01_c8" --no-progress
dynamo eval --policy "$OUT/vqbet_state_b_n01_c8" --env kitchen --episodes 50 --seed 0 --workers 2 --set temperature=0 \
    --out "$OUT/eval_vqbet_state_b_n01_c8_t0_s0.json" --no-progress
