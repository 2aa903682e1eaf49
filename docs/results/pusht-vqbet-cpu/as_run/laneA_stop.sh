#!/usr/bin/env bash
# as run (2026-12-21, 04:10): stop lane A (DynaMo) after its plain rollouts (the proprio variant is not run for this
# encoder), then the fresh-clone CI
while [ ! -s /work/exp/pusht/eval_vqbet_px_dynamo_plain_s2.json ]; do sleep 15; done
pkill -P 23749; kill 23749; sleep 2; pkill -f "vqbet_px_dynamo_proprio"; echo "lane A stopped $(date +%T)"
rm -rf /work/ci-check && git clone -q /work/main /work/ci-check && cd /work/ci-check && bash .ci/run > /work/exp/ci7.log 2>&1
echo "ci done $(date +%T): $(tail -1 /work/exp/ci7.log)"; pip install -q --no-deps -e /work/main > /dev/null 2>&1
