#!/usr/bin/env bash
# as run (2026-12-21, 05:01): row b on 100 demos from 8 task orders with perturbed execution (both settings), eval seed 0
set -euo pipefail; cd /work/main; OUT=/work/exp/kitchen; export OMP_NUM_THREADS=1
B=(--policy vqbet --preset pusht-state --set obs_horizon=10 --set pred_horizon=1 --set action_horizon=1 --steps 6000)
[ -d "$OUT/data100s_o8n01" ] || dynamo collect kitchen --episodes 100 --image-size 64 --seed 0 --state-only \
    --set orders=8 --set action_noise=0.1 --workers 1 --no-progress --out "$OUT/data100s_o8n01"
[ -f "$OUT/vqbet_state_b_o8n01/policy.json" ] || dynamo train-policy --data "$OUT/data100s_o8n01" --encoder state \
    --env kitchen "${B[@]}" --out "$OUT/vqbet_state_b_o8n01" --no-progress
dynamo eval --policy "$OUT/vqbet_state_b_o8n01" --env kitchen --episodes 50 --seed 0 --workers 1 --set temperature=0 \
    --out "$OUT/eval_vqbet_state_b_o8n01_t0_s0.json" --no-progress
