#!/usr/bin/env bash
# The second core's queue as it ran (2026-12-21): after the random-init lane, the kitchen's second DynaMo pretraining
# seed (../../kitchen-vqbet-cpu/run_pretrainseed.sh) with one evaluation seed, then the Push-T DynaMo "+ agent
# position" head once the 40-epoch encoder exists (the first core's lane does the plain head), then the kitchen's
# other two evaluation seeds.
set -u
cd "$(dirname "$0")/../../../.."
while [ -n "${WAIT_PID:-}" ] && kill -0 "$WAIT_PID" 2>/dev/null; do sleep 20; done   # the random-init lane
echo "kitchen seed 1: start $(date +%T)"
EVAL_SEEDS=0 bash docs/results/kitchen-vqbet-cpu/run_pretrainseed.sh
echo "kitchen seed 1, eval seed 0: done $(date +%T)"
while [ ! -f /work/exp/pusht/runs/dynamo40/encoder.safetensors ]; do sleep 20; done
sleep 60   # let the first lane's probe and plain head start
LANE=dynamo VARIANTS=proprio bash docs/results/pusht-vqbet-cpu/run_pixels40.sh
echo "pusht dynamo40 proprio: done $(date +%T)"
EVAL_SEEDS="1 2" bash docs/results/kitchen-vqbet-cpu/run_pretrainseed.sh
echo "kitchen seed 1, eval seeds 1 2: done $(date +%T)"
