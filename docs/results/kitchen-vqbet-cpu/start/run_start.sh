#!/usr/bin/env bash
# The kitchen state row's first task (issue 21): the `kitchen` default head (6,000 prior steps, codes at temperature
# 0.1) on the 100-demo DART store starts with the kettle in 143 of 150 rollouts where the demos do in 22 of 100.
# The same trained policy with the codes of each episode's first START_STEPS actions sampled at START_T (the code
# head's own distribution at 1.0), the rest at 0.1: `dynamo eval --set start_temperature=T --set start_steps=K`,
# 3 evaluation seeds x 50. Nothing is retrained; VARIANTS "name:T:K" (the default row is "t01:0.1:0").
set -euo pipefail
cd /work/main
OUT=${OUT:-/work/exp/kitchen}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
D=$OUT/data100s_n01; P=vqbet_state_n01_s6000
[ -d "$D" ] || dynamo collect kitchen --episodes 100 --image-size 64 --seed 0 --state-only --set action_noise=0.1 \
    --workers 1 --no-progress --out "$D"
[ -f "$OUT/$P/policy.json" ] || dynamo train-policy --data "$D" --encoder state --policy vqbet --env kitchen --steps 6000 \
    --out "$OUT/$P" --no-progress                                   # the kitchen default (deterministic: the committed row)
for V in ${VARIANTS:-"t01:0.1:0" "k1:1.0:1" "k10:1.0:10" "k30:1.0:30"}; do
  IFS=: read -r name t k <<< "$V"
  for s in 0 1 2; do
    f=$OUT/start/eval_${P}_${name}_s$s.json
    [ -f "$f" ] || dynamo eval --policy "$OUT/$P" --env kitchen --episodes 50 --seed $s --workers 1 \
        --set start_temperature=$t --set start_steps=$k --out "$f" --no-progress
  done
done
