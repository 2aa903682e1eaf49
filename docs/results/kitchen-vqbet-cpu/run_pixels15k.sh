#!/usr/bin/env bash
# The pixel column's DynaMo rows at the paper's 40 epochs (15,500 steps of 64 encoder images), as run 2026-12-21:
# pretraining and probe at two threads (77 min), then one lane per head variant side by side at one thread each
# (the head, its held-out action error, 3 evaluation seeds x 50). The random-init rows are run_pixels.sh's.
# The same commands ran as two jobs: the pretraining, then a waiter that started the two lanes when it ended.
# SEED=1: the second pretraining seed (--set seed=1, which also draws the run's 10 validation episodes anew), its own
# run and tag (dynamo_px_n01_15k_ps1, dynamo15k_ps1), as run 2026-12-22 in one job.
set -euo pipefail
H=$(cd "$(dirname "$0")" && pwd)
OUT=${OUT:-/work/exp/kitchen}
SFX=${SEED:+_ps$SEED}
export OUT SEED STEPS=15500 RUN=dynamo_px_n01_15k$SFX TAG=dynamo15k$SFX LANE=dynamo
OMP_NUM_THREADS=2 VARIANTS=" " bash "$H/run_pixels.sh"
for v in proprio plain; do
  OMP_NUM_THREADS=1 VARIANTS=$v bash "$H/run_pixels.sh" > "$OUT/lane15k${SFX}_$v.log" 2>&1 &
done
wait
