#!/usr/bin/env bash
# as run (2026-12-21, 04:29): the random-init + agent-position lane stops after its seed-0 rollouts, so that the
# kitchen DART row (laneB3.sh) fits the session
while [ ! -s /work/exp/pusht/eval_vqbet_px_random_proprio_s0.json ]; do sleep 10; done
pkill -P 27560; kill 27560; echo "random proprio cut after s0 $(date +%T)"
