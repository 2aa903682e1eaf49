#!/usr/bin/env bash
# as run (2026-12-21, 06:3x): row b on the DART store at code temperatures between argmax (0) and sampling (1), eval seed 0
set -euo pipefail; cd /work/main; OUT=/work/exp/kitchen; export OMP_NUM_THREADS=1
for T in 0.3 0.5 0.1; do
  dynamo eval --policy "$OUT/vqbet_state_b_n01" --env kitchen --episodes 50 --seed 0 --workers 2 --set temperature=$T \
      --out "$OUT/eval_vqbet_state_b_n01_t${T}_s0.json" --no-progress
done
