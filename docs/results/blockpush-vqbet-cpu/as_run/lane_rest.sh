#!/usr/bin/env bash
# the dynamo lane after its VQ-BeT (the lane script was stopped so the rollouts go to the slots): kNN, offline errors
OUT=/work/exp/blockpush; export OMP_NUM_THREADS=1; ENC=$OUT/runs/dynamo_bp8; TAG=dynamo
while [ ! -f "$OUT/vqbet_px_$TAG/policy.json" ]; do sleep 10; done
[ -f "$OUT/knn1_px_$TAG/policy.json" ] || dynamo train-policy --data "$OUT/data950" --encoder "$ENC" --policy knn \
    --env blockpush --set k=1 --set pred_horizon=8 --set action_horizon=8 --out "$OUT/knn1_px_$TAG" --no-progress
for p in vqbet_px_$TAG knn1_px_$TAG; do
  [ -f "$OUT/offline_$p/report.json" ] || dynamo eval-offline --policy "$OUT/$p" --data "$OUT/data1000" --holdout 50 \
      --out "$OUT/offline_$p" --no-plots --no-progress
done
exec /work/exp/blockpush/slot.sh
