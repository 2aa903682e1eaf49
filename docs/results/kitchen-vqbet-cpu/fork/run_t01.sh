#!/usr/bin/env bash
# as run (2026-12-21, 06:41): the DART row at code temperature 0.1 (chosen at eval seed 0) on eval seeds 1, 2; then run566n.sh
set -euo pipefail; cd /work/main; OUT=/work/exp/kitchen; export OMP_NUM_THREADS=1
for S in 1 2; do
  dynamo eval --policy "$OUT/vqbet_state_b_n01" --env kitchen --episodes 50 --seed $S --workers 2 --set temperature=0.1 \
      --out "$OUT/eval_vqbet_state_b_n01_t0.1_s$S.json" --no-progress
done
bash "$OUT/run566n.sh"
