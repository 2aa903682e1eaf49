#!/usr/bin/env bash
# lane A as run (2026-12-21): after the CI (laneA_stop.sh), the head sweep
while ! grep -q "ci done" /work/exp/pusht/laneA_stop.log; do sleep 15; done
sleep 20   # the editable install back to /work/main
cd /work/main && bash docs/results/pusht-vqbet-cpu/run_head_sweep.sh > /work/exp/pusht/sweep.log 2>&1; echo "sweep done $(date +%T)"
