#!/usr/bin/env bash
# stop run_target.sh (pid 2454) once the 40-epoch probe is written: the 96 px stage does not fit this session
while [ ! -s /work/exp/blockpush/probe_dynamo_bp40.json ]; do sleep 10; done
sleep 2; kill 2454; sleep 1; pkill -f "collect blockpush --episodes 100 --image-size 96" || true
