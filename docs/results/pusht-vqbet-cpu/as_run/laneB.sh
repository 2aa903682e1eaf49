#!/usr/bin/env bash
# lane B as run (2026-12-21): after the random-init plain Push-T pixel lane (pid 24198), the kitchen state rows
# (8 orders, then 566 demos), then the random-init + agent-position Push-T policy
while kill -0 24198 2>/dev/null; do sleep 20; done
echo "o8 start $(date +%T)"; bash /work/exp/kitchen/run_o8.sh > /work/exp/kitchen/run_o8.log 2>&1; echo "o8 done $(date +%T)"
bash /work/exp/kitchen/run566.sh > /work/exp/kitchen/run566.log 2>&1; echo "566 done $(date +%T)"
cd /work/main && LANE=random VARIANTS=proprio bash docs/results/pusht-vqbet-cpu/run_pixels.sh > /work/exp/pusht/lane_random_proprio.log 2>&1
echo "random proprio done $(date +%T)"
