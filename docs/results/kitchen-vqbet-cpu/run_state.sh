#!/usr/bin/env bash
# Franka Kitchen on the ground-truth state at CPU scale: VQ-BeT on 100 scripted-expert demos (seed 0, 64 px, so the
# same store serves the pixel column; each episode records its planned task order), 50 evaluation rollouts (eval
# seed 0), and BAKU conditioned on the task order (evaluated on its own orders in turn). Each step is skipped when
# its output exists.
set -euo pipefail
OUT=${OUT:-/work/exp/kitchen}
EPS=${EPS:-50}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
mkdir -p "$OUT"
[ -d "$OUT/data64" ] || dynamo collect kitchen --episodes 100 --image-size 64 --seed 0 --workers 1 --out "$OUT/data64"
run() {  # NAME ARGS...
  local name=$1; shift
  [ -f "$OUT/$name/policy.json" ] || dynamo train-policy --data "$OUT/data64" --encoder state --env kitchen "$@" \
      --out "$OUT/$name" --no-progress
  [ -f "$OUT/eval_$name.summary.json" ] || dynamo eval --policy "$OUT/$name" --env kitchen --episodes "$EPS" \
      --workers 1 --out "$OUT/eval_$name.json" --no-progress --json | tail -1 > "$OUT/eval_$name.summary.json"
}
run vqbet_state_a --policy vqbet --preset pusht-state --steps 6000         # the Push-T CPU row: obs 5, chunks of 5
run vqbet_state_b --policy vqbet --preset pusht-state --set obs_horizon=10 --set pred_horizon=1 --set action_horizon=1 --steps 6000  # Table 11's kitchen windows
# one policy for every task order: BAKU told the episode's order (a learned embedding per order of the store;
# evaluated on its own orders in turn, so its score is not comparable with the policies above, which meet the
# fresh seeds' orders)
run baku_task --policy baku --preset libero --steps 3000

# --- the code head (2026-12-20, later): the same policies with argmax codes, a finer tokeniser, no input noise
# (run's own evaluation samples codes at the default temperature 1)
evalt() {  # NAME TEMPERATURE: one more evaluation of a trained policy at that code-sampling temperature
  [ -f "$OUT/eval_$1_t$2.json" ] || dynamo eval --policy "$OUT/$1" --env kitchen --episodes "$EPS" --workers 1 \
      --set temperature=$2 --out "$OUT/eval_$1_t$2.json" --no-progress
}
evalt vqbet_state_a 0
evalt vqbet_state_b 0
for s in 1 2; do   # two more evaluation seeds of the best row (argmax codes)
  [ -f "$OUT/eval_vqbet_state_b_t0_s$s.json" ] || dynamo eval --policy "$OUT/vqbet_state_b" --env kitchen --episodes "$EPS" \
      --seed $s --workers 2 --set temperature=0 --out "$OUT/eval_vqbet_state_b_t0_s$s.json" --no-progress
done
B=(--policy vqbet --preset pusht-state --set obs_horizon=10 --set pred_horizon=1 --set action_horizon=1 --steps 6000)
rowb() {  # NAME DATA: row b on that store, argmax codes over eval seeds 0-2, sampled at seed 0, the error split
  [ -f "$OUT/$1/policy.json" ] || dynamo train-policy --data "$2" --encoder state --env kitchen "${B[@]}" \
      --out "$OUT/$1" --no-progress
  for s in 0 1 2; do
    [ -f "$OUT/eval_$1_t0_s$s.json" ] || dynamo eval --policy "$OUT/$1" --env kitchen --episodes "$EPS" --seed $s \
        --workers 1 --set temperature=0 --out "$OUT/eval_$1_t0_s$s.json" --no-progress
  done
  evalt "$1" 1
  python benchmarks/vqbet_errors.py "$OUT/$1" "$2"
}
run vqbet_state_c64 "${B[@]}" --set vq_codes=64 --set vqvae_steps=1000    # 64 codes a layer: the tokeniser 6x finer
evalt vqbet_state_c64 0
run vqbet_state_b_n0 "${B[@]}" --set input_noise=0                        # no input noise: the seed's arm offset is legible
evalt vqbet_state_b_n0 0
OMP_NUM_THREADS=2 run vqbet_state_b12k "${B[@]}" --steps 12000          # twice the budget (the later --steps wins)
evalt vqbet_state_b12k 0
for p in vqbet_state_b vqbet_state_c64 vqbet_state_b_n0 vqbet_state_b12k; do python benchmarks/vqbet_errors.py "$OUT/$p" "$OUT/data64"; done

# --- the paper's demo count (2026-12-21): row b on 566 state-only demos (the first 100 are data64), the same 6,000
# prior steps, argmax codes over 3 evaluation seeds and sampled codes at seed 0
[ -d "$OUT/data566s" ] || dynamo collect kitchen --episodes 566 --image-size 64 --seed 0 --state-only --workers 1 \
    --out "$OUT/data566s"
rowb vqbet_state_b566 "$OUT/data566s"

# --- the order distribution (2026-12-21): row b on 100 state-only demos planned from 8 task orders (collect --set
# orders=8: order_pool(8), about 12 demos an order) instead of one of 840 per demo; the same budget and evaluation
[ -d "$OUT/data100s_o8" ] || dynamo collect kitchen --episodes 100 --image-size 64 --seed 0 --state-only --set orders=8 \
    --workers 1 --out "$OUT/data100s_o8"
rowb vqbet_state_b_o8 "$OUT/data100s_o8"

# --- demos with recoveries (2026-12-21): row b on 100 state-only demos whose execution is perturbed (collect --set
# action_noise=0.1: the expert's command plus N(0, 0.1^2) executed, the command recorded), the same seeds and budget
[ -d "$OUT/data100s_n01" ] || dynamo collect kitchen --episodes 100 --image-size 64 --seed 0 --state-only \
    --set action_noise=0.1 --workers 1 --out "$OUT/data100s_n01"
rowb vqbet_state_b_n01 "$OUT/data100s_n01"
python benchmarks/rollout_drift.py "$OUT/vqbet_state_b_n01" "$OUT/data100s_n01" --episodes 10 --set temperature=0 \
    --ignore 26-29 --every 20
