#!/usr/bin/env bash
# one evaluation slot: takes the next unclaimed job (mkdir is the claim), one thread
OUT=/work/exp/blockpush; export OMP_NUM_THREADS=1
for job in "vqbet_px_dynamo 0" "vqbet_px_dynamo 1" "vqbet_px_dynamo 2" "knn1_px_dynamo 0" "knn1_px_random 1" "knn1_px_dynamo 1"; do
  set -- $job
  while [ ! -f "$OUT/$1/policy.json" ]; do sleep 10; done
  mkdir "$OUT/.claim_$1_s$2" 2>/dev/null || continue
  [ -f "$OUT/eval_$1_s$2.json" ] || dynamo eval --policy "$OUT/$1" --env blockpush --episodes 50 --seed $2 \
      --workers 1 --out "$OUT/eval_$1_s$2.json" --no-progress
done
