#!/usr/bin/env bash
# LIBERO Goal at CPU scale (issue 20): a goal-conditioned policy on the ground-truth state, on random-init and on
# DynaMo embeddings (both cameras). Run from anywhere; OUT holds data and runs (not committed). Each step is skipped
# when its output exists (pretraining resumes from its checkpoint).
set -euo pipefail
OUT=${OUT:-/work/exp/libero}
EPS=${EPS:-100}         # evaluation rollouts per policy: episode i has goal i % 10, so 100 = 10 per goal
STEPS=${STEPS:-1000}    # DynaMo steps of 64 frames per view (segments of 16)
POLICY=${POLICY:-mlp}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
mkdir -p "$OUT"
# 100 scripted demonstrations at 64 px (seed 0: seeds 0..99, goal = seed % 10, so 10 per goal), 2 workers
[ -d "$OUT/data64" ] || { /usr/bin/time -v dynamo collect libero_goal --episodes 100 --image-size 64 --seed 0 \
    --workers 2 --out "$OUT/data64" 2> "$OUT/collect_time.txt"; }
# DynaMo with the paper's LIBERO preset (context 5, SimSiam, z = 32, constant lr), both views, at a CPU budget
if [ ! -f "$OUT/dynamo/encoder.safetensors" ]; then
  if [ -f "$OUT/dynamo/ckpt/LATEST" ]; then R=--resume; else R=; fi
  dynamo pretrain --data "$OUT/data64" --preset libero --steps "$STEPS" --batch-size 64 --set segment_len=16 \
    --out "$OUT/dynamo" $R
fi
# the goal-conditioned policy (goal: the last frame of a demonstration of the episode's goal; in evaluation, of an
# expert demo from a seed never trained on), the same settings on every representation
case "$POLICY" in
  mlp) POL=(--policy mlp --steps 3000 --set obs_horizon=2 --set pred_horizon=8 --set action_horizon=4 --set input_noise=0.05);;
  knn) POL=(--policy knn --set k=1 --set pred_horizon=8 --set action_horizon=8);;
esac
for enc in ${ENCODERS:-state random dynamo}; do
  spec=$enc; [ "$enc" = dynamo ] && spec="$OUT/dynamo"
  [ -f "$OUT/${POLICY}_$enc/policy.json" ] || dynamo train-policy --data "$OUT/data64" --encoder "$spec" --env libero_goal \
      --goal "${POL[@]}" --out "$OUT/${POLICY}_$enc" --no-progress
  [ -f "$OUT/eval_${POLICY}_$enc.summary.json" ] || dynamo eval --policy "$OUT/${POLICY}_$enc" --env libero_goal \
      --episodes "$EPS" --workers 2 --out "$OUT/eval_${POLICY}_$enc.json" --no-progress --json \
      | tail -1 > "$OUT/eval_${POLICY}_$enc.summary.json"
done
# probes: linear R^2 of every state dim from the frozen embeddings, held-out episodes
for enc in random dynamo; do
  spec=$enc; [ "$enc" = dynamo ] && spec="$OUT/dynamo"
  [ -f "$OUT/probe_$enc.json" ] || dynamo probe --data "$OUT/data64" --encoder "$spec" --json | tail -1 > "$OUT/probe_$enc.json"
done
