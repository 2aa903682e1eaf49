#!/usr/bin/env bash
# Block Pushing, the fourth deciding experiment: the pretraining data's diversity. The 8- and 40-epoch runs saw the
# same 100 demos; this one sees 900 other demos (collect --seed 1, none of the probe store's resets) for 2 epochs
# (about the steps of 20 epochs of 100), the same preset and segments, probed on the same 100-demo store's split.
# warmup_epochs 0.5: the 5 warm-up epochs of 100 demos are about half an epoch of 900 (about 600 steps, as before).
# As run (2026-12-21): after run_target.sh, one thread, beside the kitchen state heads; 442 s to collect, 48 min to pretrain.
set -euo pipefail
OUT=${OUT:-/work/exp/blockpush}   # run_target.sh first: it collects the 100-demo probe store $OUT/data64
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
[ -d "$OUT/data900_s1" ] || dynamo collect blockpush --episodes 900 --image-size 64 --seed 1 --workers 1 --no-progress \
    --out "$OUT/data900_s1"
R=$OUT/runs/dynamo_bp2_900
if [ ! -f "$R/encoder.safetensors" ]; then
  args=(--data "$OUT/data900_s1" --preset blockpush --epochs 2 --set segment_len=16 --set ckpt_every=200 --set warmup_epochs=0.5 --no-progress --out "$R")
  if [ -f "$R/ckpt/LATEST" ]; then dynamo pretrain "${args[@]}" --resume; else dynamo pretrain "${args[@]}"; fi
fi
[ -f "$OUT/probe_dynamo_bp2_900.json" ] || dynamo probe --encoder "$R" --data "$OUT/data64" --json | tail -1 > "$OUT/probe_dynamo_bp2_900.json"
