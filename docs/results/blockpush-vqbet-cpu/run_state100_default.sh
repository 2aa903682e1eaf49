#!/usr/bin/env bash
# The Block Pushing state row from 100 oracle demos at the current `blockpush` default (24k prior steps, codes at
# temperature 0.1; the 100-demo rows of 2026-12-20 ran the Push-T CPU row at 6k steps): is 1.0 blocks reachable from
# the 100 demos? 3 evaluation seeds x 50 (seeded per episode), the held-out action error on 10 demos of other
# resets (collect --seed 1). As run 2026-12-25, two threads, alone.
set -euo pipefail; cd /work/main; OUT=${OUT:-/work/exp/blockpush}; export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
D=$OUT/data100s; H=$OUT/data10s_seed1; P=vqbet_state_100_default
[ -d "$D" ] || dynamo collect blockpush --episodes 100 --image-size 64 --seed 0 --state-only --workers 1 --no-progress --out "$D"
[ -d "$H" ] || dynamo collect blockpush --episodes 10 --image-size 64 --seed 1 --state-only --workers 1 --no-progress --out "$H"
[ -f "$OUT/$P/policy.json" ] || dynamo train-policy --data "$D" --encoder state --policy vqbet --env blockpush \
    --out "$OUT/$P" --no-progress
for s in 0 1 2; do
  [ -f "$OUT/eval_${P}_s$s.json" ] || dynamo eval --policy "$OUT/$P" --env blockpush --episodes 50 --seed $s \
      --workers 2 --out "$OUT/eval_${P}_s$s.json" --no-progress
done
[ -f "$OUT/offline_$P/report.json" ] || dynamo eval-offline --policy "$OUT/$P" --data "$H" --episodes 0-9 \
    --out "$OUT/offline_$P" --no-plots --no-progress
python benchmarks/vqbet_errors.py "$OUT/$P" "$D" > "$OUT/vqbet_errors_$P.txt"
