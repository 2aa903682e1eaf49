#!/usr/bin/env bash
# lane 2 queue: wait for the Push-T random:1 lane (pid 30507), then the Block Pushing SimSiam-target probe experiment
while kill -0 30507 2>/dev/null; do sleep 20; done
cd /work/exp/blockpush && bash run_target.sh > run_target.log 2>&1
