#!/usr/bin/env bash
# Push-T: why the VQ-BeT head fails on frozen pixel embeddings (issue 21, item 1). The `pusht` head on random-init
# embeddings fits its 100 training demos perfectly (benchmarks/vqbet_errors.py) and not the held-out ones; these
# shorter runs (6,000 prior steps) compare regularisers by the held-out action error (demos 100-119 of data120), never
# by rollouts. Each step is skipped when its output exists.
set -euo pipefail
OUT=${OUT:-/work/exp/pusht}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
run() {  # NAME SETTINGS...
  local name=$1; shift
  [ -z "${ONLY:-}" ] || [[ " $ONLY " == *" $name "* ]] || return 0   # ONLY="a b": just these
  [ -f "$OUT/sweep/$name/policy.json" ] || dynamo train-policy --data "$OUT/data64" --encoder random --policy vqbet \
      --steps 6000 "$@" --out "$OUT/sweep/$name" --no-progress
  [ -f "$OUT/sweep/offline_$name/report.json" ] || dynamo eval-offline --policy "$OUT/sweep/$name" --data "$OUT/data120" \
      --holdout 20 --out "$OUT/sweep/offline_$name" --no-plots --no-progress
  python benchmarks/vqbet_errors.py "$OUT/sweep/$name" "$OUT/data64" | tail -2
}
mkdir -p "$OUT/sweep"
run base                                                    # the pusht head (input noise 0.05, no dropout)
run noise05 --set input_noise=0.5                           # 10x the feature noise
run drop03_wd01 --set dropout=0.3 --set weight_decay=0.1    # dropout and weight decay
run noise10 --set input_noise=1.0                           # 20x: does the trend go on? (2026-12-21, second round)
