#!/usr/bin/env bash
# as run (2026-12-21): the paper's demo count (566) with DART noise 0.1, row b, code temperature 0.1, eval seeds 0-2
set -euo pipefail; cd /work/main; OUT=/work/exp/kitchen; export OMP_NUM_THREADS=2
T=${T:-0.1}
B=(--policy vqbet --preset pusht-state --set obs_horizon=10 --set pred_horizon=1 --set action_horizon=1 --steps 6000)
[ -d "$OUT/data566s_n01" ] || dynamo collect kitchen --episodes 566 --image-size 64 --seed 0 --state-only \
    --set action_noise=0.1 --workers 2 --no-progress --out "$OUT/data566s_n01"
[ -f "$OUT/vqbet_state_b_566n01/policy.json" ] || dynamo train-policy --data "$OUT/data566s_n01" --encoder state \
    --env kitchen "${B[@]}" --out "$OUT/vqbet_state_b_566n01" --no-progress
for S in 0 1 2; do
  dynamo eval --policy "$OUT/vqbet_state_b_566n01" --env kitchen --episodes 50 --seed $S --workers 2 --set temperature=$T \
      --out "$OUT/eval_vqbet_state_b_566n01_t${T}_s$S.json" --no-progress
done
