#!/usr/bin/env bash
# as run (2026-12-21, 07:2x): the Block Pushing pixel policies at the new blockpush default (codes at temperature 0.1), eval seed 0
set -euo pipefail; cd /work/main; OUT=/work/exp/blockpush; export OMP_NUM_THREADS=1
for p in vqbet_px_random vqbet_px_dynamo; do
  dynamo eval --policy "$OUT/$p" --env blockpush --episodes 50 --seed 0 --workers 2 --set temperature=0.1 \
      --out "$OUT/eval_${p}_t0.1_s0.json" --no-progress
done
