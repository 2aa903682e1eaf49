#!/usr/bin/env bash
# issue 11: DynaMo (new default) on Push-T 64 px, 100 demos, the paper's 40 epochs with frame reuse (L=16),
# 64 windows a step (5 segments); resumable (rerun this script)
set -u
D=/work/exp/data/pusht64; O=/work/exp/long; mkdir -p $O
R=$O/runs/dynamo40
args=(--data $D --preset pusht --epochs 40 --set segment_len=16 --set ckpt_every=222 --no-progress --time-limit 6000 --out $R)
if [ ! -f $R/encoder.safetensors ]; then
  if [ -f $R/ckpt/LATEST ]; then dynamo pretrain "${args[@]}" --resume; else dynamo pretrain "${args[@]}"; fi >> $O/dynamo40.log 2>&1
fi
echo "pretrain done $(date +%T)"
