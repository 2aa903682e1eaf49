#!/usr/bin/env bash
# LIBERO Goal: a second DynaMo pretraining seed for the BAKU pixel row (the same command as run.sh's DynaMo run,
# with --set seed=S), then BAKU on its embeddings over the same 50 evaluation episodes. Each step is skipped when
# its output exists (pretraining resumes from its checkpoint).
set -euo pipefail
OUT=${OUT:-/work/exp/libero}
S=${S:-1}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
if [ ! -f "$OUT/dynamo_s$S/encoder.safetensors" ]; then
  if [ -f "$OUT/dynamo_s$S/ckpt/LATEST" ]; then R=--resume; else R=; fi
  dynamo pretrain --data "$OUT/data64" --preset libero --steps 400 --batch-size 64 --set segment_len=16 \
    --set seed="$S" --out "$OUT/dynamo_s$S" --no-progress $R
fi
[ -f "$OUT/baku_dynamo_s$S/policy.json" ] || dynamo train-policy --data "$OUT/data64" --encoder "$OUT/dynamo_s$S" \
    --env libero_goal --policy baku --preset libero --steps 4000 --out "$OUT/baku_dynamo_s$S" --no-progress
[ -f "$OUT/eval_baku_dynamo_s$S.summary.json" ] || dynamo eval --policy "$OUT/baku_dynamo_s$S" --env libero_goal \
    --episodes 50 --workers 2 --out "$OUT/eval_baku_dynamo_s$S.json" --no-progress --json \
    | tail -1 > "$OUT/eval_baku_dynamo_s$S.summary.json"
