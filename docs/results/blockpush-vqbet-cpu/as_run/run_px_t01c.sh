#!/usr/bin/env bash
# as run (2026-12-21, 07:54): the rest of seeds 1, 2 with 2 workers (seed 1 random was done by run_px_t01b.sh)
set -euo pipefail; cd /work/main; OUT=/work/exp/blockpush; export OMP_NUM_THREADS=1
for sp in "1 vqbet_px_dynamo" "2 vqbet_px_random" "2 vqbet_px_dynamo"; do
  set -- $sp
  dynamo eval --policy "$OUT/$2" --env blockpush --episodes 50 --seed $1 --workers 2 --set temperature=0.1 \
      --out "$OUT/eval_${2}_t0.1_s$1.json" --no-progress
done
