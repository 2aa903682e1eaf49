#!/usr/bin/env bash
# lane B as run (2026-12-21), from 04:08: after the random-init + agent-position Push-T lane (pid 27560), the kitchen
# row on demos with recoveries (action_noise 0.1), then the 566-demo row
while kill -0 27560 2>/dev/null; do sleep 20; done
echo "random proprio done $(date +%T)"
bash /work/exp/kitchen/run_n01.sh > /work/exp/kitchen/run_n01.log 2>&1; echo "n01 done $(date +%T)"
bash /work/exp/kitchen/run566.sh > /work/exp/kitchen/run566.log 2>&1; echo "566 done $(date +%T)"
