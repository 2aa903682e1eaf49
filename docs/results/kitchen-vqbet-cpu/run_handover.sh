#!/usr/bin/env bash
# The kitchen state row on demos whose moves hand over without converging (issue 21): 100 state-only demos with
# recoveries (action_noise 0.1, as the `kitchen` default's row) of the expert at handover 3 (collect --set
# handover=3: each move hands over at 3 x its tolerance, grasps close while the hand still converges), the
# `kitchen` VQ-BeT default (temperature 0.1), 3 evaluation seeds x 50. handover 3 was chosen on the expert alone
# (handover/still.txt: still steps 10.4 % -> 3.9 %, longest still run 7 -> 2 steps, 20 / 20 noisy demos succeed).
set -euo pipefail
OUT=${OUT:-/work/exp/kitchen}
EPS=${EPS:-50}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
D=$OUT/data100s_n01_h3; P=vqbet_state_h3
[ -d "$D" ] || dynamo collect kitchen --episodes 100 --image-size 64 --seed 0 --state-only --set action_noise=0.1 \
    --set handover=3 --workers 1 --out "$D"
[ -f "$OUT/$P/policy.json" ] || dynamo train-policy --data "$D" --encoder state --policy vqbet --env kitchen --steps 6000 \
    --out "$OUT/$P" --no-progress
for s in 0 1 2; do
  [ -f "$OUT/eval_${P}_s$s.json" ] || dynamo eval --policy "$OUT/$P" --env kitchen --episodes "$EPS" --seed $s \
      --workers 1 --out "$OUT/eval_${P}_s$s.json" --no-progress
done
python benchmarks/vqbet_errors.py "$OUT/$P" "$D"
