#!/usr/bin/env bash
# A second random-init seed for the pixel column (issue 21: random init had one init seed, DynaMo two pretraining
# seeds): --encoder random:1 (torch seed 1 draws the ResNet18's weights), otherwise run_pixels.sh's random lane: the
# probe at two threads, then the `kitchen` head with and without the arm joints side by side at one thread each,
# held-out action error, evaluation seed 0 x 50 (EVAL_SEEDS="0 1 2" for all three). As run 2026-12-22, after
# run_pixels15k.sh and run_drift15k.sh.
set -euo pipefail
H=$(cd "$(dirname "$0")" && pwd)
export OUT=${OUT:-/work/exp/kitchen} LANE=random INIT=1 EVAL_SEEDS=${EVAL_SEEDS:-0}   # as run: evaluation seed 0 only (session time)
OMP_NUM_THREADS=2 VARIANTS=" " bash "$H/run_pixels.sh"
for v in plain proprio; do
  OMP_NUM_THREADS=1 VARIANTS=$v bash "$H/run_pixels.sh" > "$OUT/lane_init1_$v.log" 2>&1 &
done
wait
