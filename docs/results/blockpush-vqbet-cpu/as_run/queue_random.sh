#!/usr/bin/env bash
# the random lane's rollouts, VQ-BeT seeds first (the lane script interleaved them with kNN)
OUT=/work/exp/blockpush; export OMP_NUM_THREADS=1
while kill -0 13148 2>/dev/null; do sleep 5; done
for job in "vqbet_px_random 1" "vqbet_px_random 2" "knn1_px_random 0" "knn1_px_random 1" "knn1_px_random 2"; do
  set -- $job
  [ -f "$OUT/eval_$1_s$2.json" ] || dynamo eval --policy "$OUT/$1" --env blockpush --episodes 50 --seed $2 \
      --workers 1 --out "$OUT/eval_$1_s$2.json" --no-progress
done
