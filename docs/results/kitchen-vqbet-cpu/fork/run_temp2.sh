#!/usr/bin/env bash
# as run (2026-12-21, 06:37): more code temperatures at eval seed 0, and 8 orders + DART at 0.1
set -euo pipefail; cd /work/main; OUT=/work/exp/kitchen; export OMP_NUM_THREADS=1
for T in 0.05 0.2; do
  dynamo eval --policy "$OUT/vqbet_state_b_n01" --env kitchen --episodes 50 --seed 0 --workers 2 --set temperature=$T \
      --out "$OUT/eval_vqbet_state_b_n01_t${T}_s0.json" --no-progress
done
dynamo eval --policy "$OUT/vqbet_state_b_o8n01" --env kitchen --episodes 50 --seed 0 --workers 2 --set temperature=0.1 \
    --out "$OUT/eval_vqbet_state_b_o8n01_t0.1_s0.json" --no-progress
