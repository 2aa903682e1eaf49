#!/usr/bin/env bash
# lane B as run (2026-12-21), from 03:30: after the kitchen 8-order row (run_o8.sh, pid 26532), the random-init +
# agent-position Push-T policy (so that the +agent pair finishes), then the kitchen 566-demo row
while kill -0 26532 2>/dev/null; do sleep 20; done
echo "o8 done $(date +%T)"
cd /work/main && LANE=random VARIANTS=proprio bash docs/results/pusht-vqbet-cpu/run_pixels.sh > /work/exp/pusht/lane_random_proprio.log 2>&1
echo "random proprio done $(date +%T)"
bash /work/exp/kitchen/run566.sh > /work/exp/kitchen/run566.log 2>&1; echo "566 done $(date +%T)"
