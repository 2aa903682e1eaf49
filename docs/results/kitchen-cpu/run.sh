#!/usr/bin/env bash
# Franka Kitchen at CPU scale (issue 15): a policy on the ground-truth state, on random-init and on DynaMo embeddings.
# Run from anywhere; OUT holds data and runs (not committed). Each step is resumable / skipped when done.
set -euo pipefail
OUT=${OUT:-/work/exp/kitchen}
EPS=${EPS:-20}          # evaluation rollouts per policy (seed 0)
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
mkdir -p "$OUT"
# 100 scripted demonstrations at 64 px (seed 0), 2 workers
[ -d "$OUT/data64" ] || dynamo collect kitchen --episodes 100 --image-size 64 --seed 0 --workers 2 --out "$OUT/data64"
# DynaMo with the paper's kitchen preset (context 2, SimSiam, z = 64), at a CPU budget: STEPS steps of 64 windows
# (frame reuse: segments of 16 frames), stopped and resumed by --time-limit if need be
STEPS=${STEPS:-1500}
if [ ! -f "$OUT/dynamo/encoder.safetensors" ]; then
  if [ -f "$OUT/dynamo/ckpt/LATEST" ]; then R=--resume; else R=; fi
  dynamo pretrain --data "$OUT/data64" --preset kitchen --steps "$STEPS" --batch-size 64 --set segment_len=16 \
    --out "$OUT/dynamo" $R
fi
# the same policy on three representations: MLP with action chunking (2 frames, 8 predicted, 4 executed), 3000 steps
POL=(--policy mlp --env kitchen --steps 3000 --set obs_horizon=2 --set pred_horizon=8 --set action_horizon=4)
for enc in state random dynamo; do
  spec=$enc; [ "$enc" = dynamo ] && spec="$OUT/dynamo"
  [ -f "$OUT/pol_$enc/policy.json" ] || dynamo train-policy --data "$OUT/data64" --encoder "$spec" "${POL[@]}" \
      --out "$OUT/pol_$enc" --no-progress
  dynamo eval --policy "$OUT/pol_$enc" --env kitchen --episodes "$EPS" --workers 2 --out "$OUT/eval_$enc.json" \
      --overwrite --no-progress --json | tail -1 > "$OUT/eval_$enc.summary.json"
done
# probes: linear R^2 of every state dim from the frozen embeddings, held-out episodes
for enc in random dynamo; do
  spec=$enc; [ "$enc" = dynamo ] && spec="$OUT/dynamo"
  [ -f "$OUT/probe_$enc.json" ] || dynamo probe --data "$OUT/data64" --encoder "$spec" --json | tail -1 > "$OUT/probe_$enc.json"
done
# the same three representations with kNN (VINN), k = 1 (one demonstration's chunk: averaging neighbours would mix
# demonstrations that do other tasks in another order), chunks of 8, set before any kitchen rollout
for enc in state random dynamo; do
  spec=$enc; [ "$enc" = dynamo ] && spec="$OUT/dynamo"
  [ -f "$OUT/knn_$enc/policy.json" ] || dynamo train-policy --data "$OUT/data64" --encoder "$spec" --policy knn \
      --env kitchen --set k=1 --set pred_horizon=8 --set action_horizon=8 --out "$OUT/knn_$enc" --no-progress
  dynamo eval --policy "$OUT/knn_$enc" --env kitchen --episodes "$EPS" --workers 2 --out "$OUT/eval_knn_$enc.json" \
      --overwrite --no-progress --json | tail -1 > "$OUT/eval_knn_$enc.summary.json"
done
# kNN given the arm's 9 joint positions (--proprio 9), carrying half of the distance (proprio_share 0.5, the value
# issue 11 fixed for Push-T; not tuned here)
for enc in random dynamo; do
  spec=$enc; [ "$enc" = dynamo ] && spec="$OUT/dynamo"
  [ -f "$OUT/knnp_$enc/policy.json" ] || dynamo train-policy --data "$OUT/data64" --encoder "$spec" --policy knn \
      --env kitchen --proprio 9 --set proprio_share=0.5 --set k=1 --set pred_horizon=8 --set action_horizon=8 \
      --out "$OUT/knnp_$enc" --no-progress
  dynamo eval --policy "$OUT/knnp_$enc" --env kitchen --episodes "$EPS" --workers 2 --out "$OUT/eval_knnp_$enc.json" \
      --overwrite --no-progress --json | tail -1 > "$OUT/eval_knnp_$enc.summary.json"
done
