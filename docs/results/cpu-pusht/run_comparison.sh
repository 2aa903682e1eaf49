#!/usr/bin/env bash
# issue 11 item 4: Push-T 64 px, 100 demos: DynaMo (8 epochs, L=16, 142k encoder images) vs random init, MoCo-v3,
# BYOL at the same encoder images (1776 steps x 80 images); kNN (1-NN, 12-action chunks), 3 eval seeds x 20 rollouts
set -u
D=/work/exp/data/pusht64; O=/work/exp/pt4; mkdir -p $O
while [ ! -f /work/exp/long/runs/dynamo/encoder.safetensors ]; do sleep 20; done
probe() { [ -f $O/probe_$1.json ] || dynamo probe --encoder $2 --data $D --json 2>/dev/null | tail -1 > $O/probe_$1.json; }
evals() { name=$1; enc=$2
  for s in 0 1 2; do
    P=$O/pol/knn_$name
    [ -f $P/policy.json ] || dynamo train-policy --encoder $enc --data $D --policy knn --env pusht --preset pusht-state --out $P --no-progress > $O/knn_$name.log 2>&1
    [ -s $O/eval_${name}_s$s.json ] || dynamo eval --policy $P --env pusht --episodes 20 --seed $s --workers 1 --no-progress --json 2>/dev/null | grep '^{' | tail -1 > $O/eval_${name}_s$s.json
    echo "$name s$s $(date +%T) $(cut -c1-160 $O/eval_${name}_s$s.json)"
  done; }
ssl() { m=$1; R=$O/runs/$m
  [ -f $R/encoder.safetensors ] || dynamo pretrain --data $D --preset pusht --method $m --steps 1776 --batch-size 40 --set ckpt_every=200 --no-progress --out $R $( [ -f $R/ckpt/LATEST ] && echo --resume ) > $O/$m.log 2>&1
  echo "$m pretrained $(date +%T)"; }
( ssl moco; ssl byol ) &
probe dynamo /work/exp/long/runs/dynamo
evals random random
evals dynamo /work/exp/long/runs/dynamo
evals state state
wait
for m in moco byol; do probe $m $O/runs/$m; evals $m $O/runs/$m; done
echo "all done $(date +%T)"
