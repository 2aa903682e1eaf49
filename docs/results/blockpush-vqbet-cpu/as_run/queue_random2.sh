#!/usr/bin/env bash
OUT=/work/exp/blockpush; export OMP_NUM_THREADS=1
while kill -0 13948 2>/dev/null; do sleep 5; done
[ -f "$OUT/eval_knn1_px_random_s0.json" ] || dynamo eval --policy "$OUT/knn1_px_random" --env blockpush --episodes 50 --seed 0       --workers 1 --out "$OUT/eval_knn1_px_random_s0.json" --no-progress
