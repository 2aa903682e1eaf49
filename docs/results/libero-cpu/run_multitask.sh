#!/usr/bin/env bash
# LIBERO Goal, one policy for all ten goals on the ground-truth state (issue 22): BAKU conditioned on the task
# (a learned embedding per goal), against the goal-conditioned VQ-BeT and kNN (goal: the last frame of an expert
# demo of the episode's goal, from a seed never trained on) on the same 100 demos. Needs run.sh's data64.
# Each step is skipped when its output exists.
set -euo pipefail
OUT=${OUT:-/work/exp/libero}
EPS=${EPS:-100}         # rollouts per policy: episode i has goal i % 10, so 100 = 10 per goal
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
for pol in ${POLICIES:-baku vqbet knn}; do
  case "$pol" in
    baku)  ARGS=(--policy baku --preset libero --steps 4000);;               # task token; chunk 10, temporal ensembling
    vqbet) ARGS=(--policy vqbet --preset libero --goal --steps 3000);;       # Table 11's LIBERO row (window 10)
    knn)   ARGS=(--policy knn --goal --set k=1 --set pred_horizon=8 --set action_horizon=8);;
  esac
  [ -f "$OUT/${pol}_state/policy.json" ] || dynamo train-policy --data "$OUT/data64" --encoder state --env libero_goal \
      "${ARGS[@]}" --out "$OUT/${pol}_state" --no-progress
  [ -f "$OUT/eval_${pol}_state.summary.json" ] || dynamo eval --policy "$OUT/${pol}_state" --env libero_goal \
      --episodes "$EPS" --workers 2 --out "$OUT/eval_${pol}_state.json" --no-progress --json \
      | tail -1 > "$OUT/eval_${pol}_state.summary.json"
done
