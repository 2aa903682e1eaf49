#!/usr/bin/env bash
# The paper's demo count at the matched number of passes (issue 21): 566 DART demos (collect --set action_noise=0.1,
# 156,039 steps; the first 100 are the 100-demo store) under the `kitchen` default head, with 34,000 prior steps
# instead of 6,000: 6,000 steps of 128 windows are 27.7 passes over the 100-demo store's 27,750 windows, 34,000 the
# same 27.9 passes over the 566 demos' (run566n.sh: 6,000 steps, 5 passes, 1.69 +- 0.10). 3 evaluation seeds x 50,
# the error split on the windows of its first 100 demos (vqbet_errors.py) and the held-out action error on 10 demos
# of other resets (below). One thread, beside one other job. The kitchen default since 2026-12-25 (28 epochs) is this budget.
set -euo pipefail; cd /work/main; OUT=${OUT:-/work/exp/kitchen}; export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
D=$OUT/data566s_n01; P=vqbet_state_n01_566_34k
[ -d "$D" ] || dynamo collect kitchen --episodes 566 --image-size 64 --seed 0 --state-only --set action_noise=0.1 \
    --workers 1 --no-progress --out "$D"
[ -f "$OUT/$P/policy.json" ] || dynamo train-policy --data "$D" --encoder state --policy vqbet --env kitchen \
    --set steps=34000 --out "$OUT/$P" --no-progress
for s in 0 1 2; do
  [ -f "$OUT/eval_${P}_s$s.json" ] || dynamo eval --policy "$OUT/$P" --env kitchen --episodes 50 --seed $s \
      --workers 1 --out "$OUT/eval_${P}_s$s.json" --no-progress
done
python benchmarks/vqbet_errors.py "$OUT/$P" "$OUT/data100s_n01" > "$OUT/vqbet_errors_${P}.txt"
# held-out action error on 10 demos of other resets (collect --seed 1: none of the 566 training demos), both heads
H=$OUT/data10s_n01_seed1
[ -d "$H" ] || dynamo collect kitchen --episodes 10 --image-size 64 --seed 1 --state-only --set action_noise=0.1 \
    --workers 1 --no-progress --out "$H"
[ -f "$OUT/offline_566_34k_seed1/report.json" ] || dynamo eval-offline --policy "$OUT/$P" --data "$H" --episodes 0-9 \
    --out "$OUT/offline_566_34k_seed1" --no-plots --no-progress
[ -f "$OUT/offline_s6000_seed1/report.json" ] || dynamo eval-offline --policy "$OUT/vqbet_state_n01_s6000" --data "$H" \
    --episodes 0-9 --out "$OUT/offline_s6000_seed1" --no-plots --no-progress   # start/run_start.sh trains it
