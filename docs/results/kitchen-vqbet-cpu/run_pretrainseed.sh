#!/usr/bin/env bash
# A second DynaMo pretraining seed for the pixel column's "+ arm joints" row (run after run_pixels.sh / px_queue.sh,
# whose store it reuses): the same pretraining command with --set seed=1 (which also draws the run's own 10
# validation episodes anew), probed, then the same `kitchen` VQ-BeT head with --proprio 9, its held-out action error,
# and rollouts at evaluation seeds $EVAL_SEEDS x 50. One thread; each step is skipped when its output exists.
set -euo pipefail
OUT=${OUT:-/work/exp/kitchen}
EVAL_SEEDS=${EVAL_SEEDS:-"0 1 2"}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
D=$OUT/px110_n01; T=$OUT/px100_n01
R=$OUT/runs/dynamo_px_n01_ps1
args=(--data "$T" --preset kitchen --steps 3000 --batch-size 64 --set segment_len=16 --set ckpt_every=100 --set seed=1
      --no-progress --out "$R")
if [ ! -f "$R/encoder.safetensors" ]; then
  if [ -f "$R/ckpt/LATEST" ]; then dynamo pretrain "${args[@]}" --resume; else dynamo pretrain "${args[@]}"; fi
fi
[ -f "$OUT/probe_px_dynamo_ps1.json" ] || dynamo probe --encoder "$R" --data "$T" --json | tail -1 > "$OUT/probe_px_dynamo_ps1.json"
P=vqbet_px_dynamo_ps1_proprio
[ -f "$OUT/$P/policy.json" ] || dynamo train-policy --data "$T" --encoder "$R" --policy vqbet --env kitchen --steps 6000 --proprio 9 \
    --out "$OUT/$P" --no-progress
[ -f "$OUT/offline_$P/report.json" ] || dynamo eval-offline --policy "$OUT/$P" --data "$D" --holdout 10 \
    --out "$OUT/offline_$P" --no-plots --no-progress
for s in $EVAL_SEEDS; do
  [ -f "$OUT/eval_${P}_s$s.json" ] || dynamo eval --policy "$OUT/$P" --env kitchen --episodes 50 --seed $s \
      --workers 1 --out "$OUT/eval_${P}_s$s.json" --no-progress
done
