#!/usr/bin/env bash
# The deciding experiments of the pixel column (README, "The experiments that would decide it"), each judged by the
# held-out block probe before any policy is trained: why does DynaMo read the blocks worse than random init at 8 epochs?
# 1. the preset: the same pretraining command as run_pixels.sh (--preset blockpush, 8 epochs of the 100-demo store,
#    segment_len 16, both views at 64 px) with Push-T's SimSiam target and no forward-dynamics dropout;
# 2. the budget: the paper's preset (EMA) at the paper's 40 epochs of the same 100 demos;
# 3. the resolution: the store re-collected at 96 px (the same seed), random init and the 8-epoch EMA command.
# Random init is probed again on the re-collected store first, to check that the store is the one the README probed.
# One thread; each step is skipped when its output exists; the pretraining resumes from its checkpoint when rerun.
set -euo pipefail
OUT=${OUT:-/work/exp/blockpush}
pretrain_once() {   # the run $R with "${args[@]}", resumed from its checkpoint if one exists, skipped when it finished
  [ -f "$R/encoder.safetensors" ] && return 0
  if [ -f "$R/ckpt/LATEST" ]; then dynamo pretrain "${args[@]}" --resume; else dynamo pretrain "${args[@]}"; fi
}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
[ -d "$OUT/data64" ] || dynamo collect blockpush --episodes 100 --image-size 64 --seed 0 --workers 1 --out "$OUT/data64"
[ -f "$OUT/probe_random.json" ] || dynamo probe --encoder random --data "$OUT/data64" --json | tail -1 > "$OUT/probe_random.json"
R=$OUT/runs/dynamo_bp8_simsiam
args=(--data "$OUT/data64" --preset blockpush --epochs 8 --set segment_len=16 --set ckpt_every=100
      --set target=simsiam --set fd_dropout=0 --no-progress --out "$R")
pretrain_once
[ -f "$OUT/probe_dynamo_simsiam.json" ] || dynamo probe --encoder "$R" --data "$OUT/data64" --json | tail -1 \
    > "$OUT/probe_dynamo_simsiam.json"
R=$OUT/runs/dynamo_bp40
args=(--data "$OUT/data64" --preset blockpush --epochs 40 --set segment_len=16 --set ckpt_every=200 --no-progress --out "$R")
pretrain_once
[ -f "$OUT/probe_dynamo_bp40.json" ] || dynamo probe --encoder "$R" --data "$OUT/data64" --json | tail -1 > "$OUT/probe_dynamo_bp40.json"
[ -d "$OUT/data96" ] || dynamo collect blockpush --episodes 100 --image-size 96 --seed 0 --workers 1 --out "$OUT/data96"
[ -f "$OUT/probe_random_96.json" ] || dynamo probe --encoder random --data "$OUT/data96" --json | tail -1 > "$OUT/probe_random_96.json"
R=$OUT/runs/dynamo_bp8_96
args=(--data "$OUT/data96" --preset blockpush --epochs 8 --set segment_len=16 --set ckpt_every=100 --no-progress --out "$R")
pretrain_once
[ -f "$OUT/probe_dynamo_bp8_96.json" ] || dynamo probe --encoder "$R" --data "$OUT/data96" --json | tail -1 > "$OUT/probe_dynamo_bp8_96.json"
