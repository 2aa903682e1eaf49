#!/usr/bin/env bash
# A second head training seed for the two "+ arm joints" rows of the pixel column (run after run_pixels.sh /
# px_queue.sh, whose store and DynaMo run it reuses): the same command with --seed 1, one evaluation seed x 50.
# LANE=random | dynamo, the two side by side at one thread each.
set -euo pipefail
OUT=${OUT:-/work/exp/kitchen}
LANE=${LANE:?set LANE=random or LANE=dynamo}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
T=$OUT/px100_n01
ENC=random; [ "$LANE" = dynamo ] && ENC=$OUT/runs/dynamo_px_n01
P=$OUT/vqbet_px_${LANE}_proprio_hs1
[ -f "$P/policy.json" ] || dynamo train-policy --data "$T" --encoder "$ENC" --policy vqbet --env kitchen --steps 6000 --proprio 9 \
    --seed 1 --out "$P" --no-progress
[ -f "$OUT/eval_vqbet_px_${LANE}_proprio_hs1_s0.json" ] || dynamo eval --policy "$P" --env kitchen --episodes 50 \
    --seed 0 --workers 1 --out "$OUT/eval_vqbet_px_${LANE}_proprio_hs1_s0.json" --no-progress
