#!/usr/bin/env bash
# Franka Kitchen pixel column at CPU scale (issue 21): DynaMo (the paper's `kitchen` preset: context 2, SimSiam,
# z = 64) against random init, each frozen under the `kitchen` VQ-BeT default (the state row's head: window 10,
# one action a step, 6k prior steps, codes at temperature 0.1), with and without the arm's 9 joint positions
# (--proprio 9). Data: 110 pixel demos with recoveries (collect --set action_noise=0.1, the store the `kitchen`
# default was chosen on, state-only there), the first 100 to pretrain and fit on, the last 10 held out for the
# offline action error (the probes hold out the pretraining run's own 10 validation episodes of the 100). Rollouts: 3 evaluation seeds x 50.
# LANE=random | dynamo (the two lanes side by side at one thread each). Each step is skipped when its output exists.
# LANE=random INIT=1: random init with torch seed 1 (--encoder random:1), its own tag random_init1. EVAL_SEEDS="0": fewer seeds.
# A longer pretraining is its own run and tag: STEPS=15500 RUN=dynamo_px_n01_15k TAG=dynamo15k (VARIANTS=" ": only
# pretrain and probe, at OMP_NUM_THREADS=2; then one lane per variant at one thread). SEED=1 adds --set seed=1 to the
# pretraining (its own run and tag: run_pixels15k.sh names them).
set -euo pipefail
OUT=${OUT:-/work/exp/kitchen}
EPS=${EPS:-50}
LANE=${LANE:?set LANE=random or LANE=dynamo}
VARIANTS=${VARIANTS:-"plain proprio"}
STEPS=${STEPS:-3000}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
D=$OUT/px110_n01; T=$OUT/px100_n01
[ -d "$D" ] || dynamo collect kitchen --episodes 110 --image-size 64 --seed 0 --set action_noise=0.1 --workers 2 --out "$D"
[ -d "$T" ] || dynamo eval-offline --data "$D" --holdout 10 --write-train "$T"
if [ "$LANE" = dynamo ]; then
  # STEPS steps of 64 encoder images (segments of 16 frames reused as 2-frame windows), resumable: rerun
  R=$OUT/runs/${RUN:-dynamo_px_n01}
  args=(--data "$T" --preset kitchen --steps "$STEPS" --batch-size 64 --set segment_len=16 --set ckpt_every=100
        --no-progress --out "$R")
  if [ -n "${SEED:-}" ]; then args+=(--set "seed=$SEED"); fi
  if [ ! -f "$R/encoder.safetensors" ]; then
    if [ -f "$R/ckpt/LATEST" ]; then dynamo pretrain "${args[@]}" --resume; else dynamo pretrain "${args[@]}"; fi
  fi
  ENC=$R; TAG=${TAG:-dynamo}
else
  ENC=random${INIT:+:$INIT}; TAG=random${INIT:+_init$INIT}   # INIT=1: random init seed 1 (--encoder random:1)
fi
[ -f "$OUT/probe_px_$TAG.json" ] || dynamo probe --encoder "$ENC" --data "$T" --json | tail -1 > "$OUT/probe_px_$TAG.json"
for v in $VARIANTS; do
  P=vqbet_px_${TAG}_$v
  extra=(); [ "$v" = proprio ] && extra=(--proprio 9)
  [ -f "$OUT/$P/policy.json" ] || dynamo train-policy --data "$T" --encoder "$ENC" --policy vqbet --env kitchen --steps 6000 \
      "${extra[@]}" --out "$OUT/$P" --no-progress                 # the kitchen default
  [ -f "$OUT/offline_$P/report.json" ] || dynamo eval-offline --policy "$OUT/$P" --data "$D" --holdout 10 \
      --out "$OUT/offline_$P" --no-plots --no-progress
  for s in ${EVAL_SEEDS:-0 1 2}; do
    [ -f "$OUT/eval_${P}_s$s.json" ] || dynamo eval --policy "$OUT/$P" --env kitchen --episodes "$EPS" --seed $s \
        --workers 1 --out "$OUT/eval_${P}_s$s.json" --no-progress
  done
done
