#!/usr/bin/env bash
# issue 11 item 4 (part): DynaMo (new default) on Push-T 64 px, 100 demos, 8 epochs with frame reuse (L=16),
# the paper's 64 windows per step; resumable (rerun this script)
set -u
D=/work/exp/data/pusht64; O=/work/exp/long; mkdir -p $O
R=$O/runs/dynamo
args=(--data $D --preset pusht --epochs 8 --set warmup_epochs=1 --set segment_len=16 --set ckpt_every=100 --no-progress --out $R)
if [ ! -f $R/encoder.safetensors ]; then
  if [ -f $R/ckpt/LATEST ]; then dynamo pretrain "${args[@]}" --resume; else dynamo pretrain "${args[@]}"; fi >> $O/dynamo.log 2>&1
fi
echo "pretrain done $(date +%T)"
