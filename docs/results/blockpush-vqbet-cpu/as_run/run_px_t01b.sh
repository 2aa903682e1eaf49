#!/usr/bin/env bash
# as run (2026-12-21, 07:35): the same, eval seeds 1 and 2
set -euo pipefail; cd /work/main; OUT=/work/exp/blockpush; export OMP_NUM_THREADS=1
for s in 1 2; do for p in vqbet_px_random vqbet_px_dynamo; do
  dynamo eval --policy "$OUT/$p" --env blockpush --episodes 50 --seed $s --workers 1 --set temperature=0.1 \
      --out "$OUT/eval_${p}_t0.1_s$s.json" --no-progress
done; done
