#!/usr/bin/env bash
# Push-T pixel column at CPU scale (issue 21): DynaMo (the `pusht` preset, 8 epochs, segment_len 16: the encoder of
# ../cpu-pusht, whose block probes are the best measured here) against random init, each frozen under the `pusht`
# VQ-BeT default (the state row's head: 24k prior steps, sampled codes), with and without the agent position
# (--proprio 2), trained on the 100 demos of run_state.sh (data64). Offline held-out action error: demos 100-119 of
# data120 (the same seeds, so its first 100 are data64). Rollouts: 3 evaluation seeds x 50.
# LANE=random | dynamo (run the two lanes side by side at one thread each). Each step is skipped when its output exists.
set -euo pipefail
OUT=${OUT:-/work/exp/pusht}
EPS=${EPS:-50}
LANE=${LANE:?set LANE=random or LANE=dynamo}
VARIANTS=${VARIANTS:-"plain proprio"}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
[ -d "$OUT/data64" ] || dynamo collect pusht --episodes 100 --image-size 64 --seed 0 --workers 1 --out "$OUT/data64"
[ -d "$OUT/data120" ] || dynamo collect pusht --episodes 120 --image-size 64 --seed 0 --workers 1 --out "$OUT/data120"
if [ "$LANE" = dynamo ]; then
  R=$OUT/runs/dynamo8          # 8 of the paper's 40 epochs, 64 windows a step as segments of 16 frames (resumable)
  args=(--data "$OUT/data64" --preset pusht --epochs 8 --set warmup_epochs=1 --set segment_len=16 --set ckpt_every=100
        --no-progress --out "$R")
  if [ ! -f "$R/encoder.safetensors" ]; then
    if [ -f "$R/ckpt/LATEST" ]; then dynamo pretrain "${args[@]}" --resume; else dynamo pretrain "${args[@]}"; fi
  fi
  ENC=$R; TAG=dynamo
else
  ENC=random; TAG=random
fi
[ -f "$OUT/probe_$TAG.json" ] || dynamo probe --encoder "$ENC" --data "$OUT/data64" --json | tail -1 > "$OUT/probe_$TAG.json"
for v in $VARIANTS; do
  P=vqbet_px_${TAG}_$v
  extra=(); [ "$v" = proprio ] && extra=(--proprio 2)
  [ -f "$OUT/$P/policy.json" ] || dynamo train-policy --data "$OUT/data64" --encoder "$ENC" --policy vqbet \
      "${extra[@]}" --out "$OUT/$P" --no-progress                  # env and preset from the store: pusht
  [ -f "$OUT/offline_$P/report.json" ] || dynamo eval-offline --policy "$OUT/$P" --data "$OUT/data120" --holdout 20 \
      --out "$OUT/offline_$P" --no-plots --no-progress
  for s in 0 1 2; do
    [ -f "$OUT/eval_${P}_s$s.json" ] || dynamo eval --policy "$OUT/$P" --episodes "$EPS" --seed $s --workers 1 \
        --out "$OUT/eval_${P}_s$s.json" --no-progress
  done
done
