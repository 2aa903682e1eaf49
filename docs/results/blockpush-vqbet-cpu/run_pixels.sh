#!/usr/bin/env bash
# Block Pushing pixel column at CPU scale (issue 21): DynaMo (the paper's `blockpush` preset: EMA target, z = 16,
# both views at 64 px) against random init, each frozen under the `blockpush` VQ-BeT default (the state row's head)
# and the 1-NN, trained on the embeddings of the first 950 of the 1,000 oracle demos of run_state.sh; the last 50
# are held out for the offline action error. Rollouts: 3 evaluation seeds x 50, argmax codes (the default).
# LANE=random | dynamo (run the two lanes side by side at one thread each). Each step is skipped when its output exists.
# As run (2026-12-21) the lanes were stopped before their rollouts, which as_run/slot.sh ran instead (VQ-BeT seeds first;
# the 1-NN at seed 0 only).
set -euo pipefail
OUT=${OUT:-/work/exp/blockpush}
EPS=${EPS:-50}
LANE=${LANE:?set LANE=random or LANE=dynamo}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
[ -d "$OUT/data1000" ] || dynamo collect blockpush --episodes 1000 --image-size 64 --seed 0 --workers 1 --out "$OUT/data1000"
[ -d "$OUT/data950" ] || dynamo eval-offline --data "$OUT/data1000" --holdout 50 --write-train "$OUT/data950"
if [ "$LANE" = dynamo ]; then
  # pretraining on the first 100 demos (data64 of run_state.sh: the same seed, so data1000's first 100), 8 epochs,
  # 64 windows a step as segments of 16 frames; its 10 held-out episodes are the probes' (resumable: rerun)
  R=$OUT/runs/dynamo_bp8
  args=(--data "$OUT/data64" --preset blockpush --epochs 8 --set segment_len=16 --set ckpt_every=100 --no-progress --out "$R")
  if [ ! -f "$R/encoder.safetensors" ]; then
    if [ -f "$R/ckpt/LATEST" ]; then dynamo pretrain "${args[@]}" --resume; else dynamo pretrain "${args[@]}"; fi
  fi
  ENC=$R; TAG=dynamo
else
  ENC=random; TAG=random
fi
[ -f "$OUT/probe_$TAG.json" ] || dynamo probe --encoder "$ENC" --data "$OUT/data64" --json | tail -1 > "$OUT/probe_$TAG.json"
[ -f "$OUT/vqbet_px_$TAG/policy.json" ] || dynamo train-policy --data "$OUT/data950" --encoder "$ENC" --policy vqbet \
    --env blockpush --out "$OUT/vqbet_px_$TAG" --no-progress          # the blockpush default: 24k prior steps, argmax
[ -f "$OUT/knn1_px_$TAG/policy.json" ] || dynamo train-policy --data "$OUT/data950" --encoder "$ENC" --policy knn \
    --env blockpush --set k=1 --set pred_horizon=8 --set action_horizon=8 --out "$OUT/knn1_px_$TAG" --no-progress
for p in vqbet_px_$TAG knn1_px_$TAG; do
  [ -f "$OUT/offline_$p/report.json" ] || dynamo eval-offline --policy "$OUT/$p" --data "$OUT/data1000" --holdout 50 \
      --out "$OUT/offline_$p" --no-plots --no-progress
done
for p in vqbet_px_$TAG knn1_px_$TAG; do
  for s in 0 1 2; do
    [ -f "$OUT/eval_${p}_s$s.json" ] || dynamo eval --policy "$OUT/$p" --env blockpush --episodes "$EPS" --seed $s \
        --workers 1 --out "$OUT/eval_${p}_s$s.json" --no-progress
  done
done
