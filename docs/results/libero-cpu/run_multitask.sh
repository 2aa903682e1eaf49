#!/usr/bin/env bash
# LIBERO Goal, one policy for all ten goals on the ground-truth state (issue 22): BAKU conditioned on the task
# (a learned embedding per goal), against the goal-conditioned VQ-BeT and kNN (goal: the last frame of an expert
# demo of the episode's goal, from a seed never trained on) on the same 100 demos. Needs run.sh's data64 (and, for
# the pixel rows, its DynaMo run). Each step is skipped when its output exists.
#   state rows:  bash run_multitask.sh
#   pixel rows:  ENCODERS="random dynamo" POLICIES=baku EPS=50 bash run_multitask.sh   (both cameras, frozen)
set -euo pipefail
OUT=${OUT:-/work/exp/libero}
EPS=${EPS:-100}         # rollouts per policy: episode i has goal i % 10, so 100 = 10 per goal
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
for enc in ${ENCODERS:-state}; do
spec=$enc; [ "$enc" = dynamo ] && spec="$OUT/dynamo"
for pol in ${POLICIES:-baku vqbet knn}; do
  case "$pol" in
    baku)  ARGS=(--policy baku --preset libero --steps 4000);;               # task token; chunk 10, temporal ensembling
    vqbet) ARGS=(--policy vqbet --preset libero --goal --steps 3000);;       # Table 11's LIBERO row (window 10)
    knn)   ARGS=(--policy knn --goal --set k=1 --set pred_horizon=8 --set action_horizon=8);;
  esac
  [ -f "$OUT/${pol}_$enc/policy.json" ] || dynamo train-policy --data "$OUT/data64" --encoder "$spec" --env libero_goal \
      "${ARGS[@]}" --out "$OUT/${pol}_$enc" --no-progress
  [ -f "$OUT/eval_${pol}_$enc.summary.json" ] || dynamo eval --policy "$OUT/${pol}_$enc" --env libero_goal \
      --episodes "$EPS" --workers 2 --out "$OUT/eval_${pol}_$enc.json" --no-progress --json \
      | tail -1 > "$OUT/eval_${pol}_$enc.summary.json"
done
done
