#!/usr/bin/env bash
# lane 1, after the pretraining (pid 30423) ends: the + agent head first, then plain
while kill -0 30423 2>/dev/null; do sleep 20; done
cd /work/exp/pusht && LANE=dynamo PSEED=1 VARIANTS="proprio plain" bash run40.sh >> lane_dynamo_ps1.log 2>&1
