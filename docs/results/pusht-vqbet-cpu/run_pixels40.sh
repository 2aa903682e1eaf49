#!/usr/bin/env bash
# Push-T pixel column at CPU scale (issue 21), second round: the 40-epoch DynaMo encoder of ../cpu-pusht40 (the
# `pusht` preset, 40 epochs, segment_len 16, 8,880 steps) against random init, each frozen under the regularised head
# of run_head_sweep.sh (the `pusht` VQ-BeT at 6,000 prior steps with input noise $NOISE: chosen on the held-out action
# error of random-init embeddings, before any rollout), with and without the agent position (--proprio 2).
# Store: data64 (100 demos); held-out: demos 100-119 of data120; rollouts: 3 evaluation seeds x 50.
# LANE=random | dynamo (two lanes side by side at one thread each). Each step is skipped when its output exists;
# the pretraining resumes from its last checkpoint when rerun. PSEED=N (default 0, the first round) repeats a lane with
# another pretraining seed (--set seed=N) or another random init (--encoder random:N); N > 0 gets its own names.
set -euo pipefail
OUT=${OUT:-/work/exp/pusht}
EPS=${EPS:-50}
NOISE=${NOISE:-0.5}
LANE=${LANE:?set LANE=random or LANE=dynamo}
VARIANTS=${VARIANTS:-"plain proprio"}
PSEED=${PSEED:-0}
SFX=""; SEEDARG=(); [ "$PSEED" = 0 ] || { SFX=_ps$PSEED; SEEDARG=(--set seed="$PSEED"); }
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
[ -d "$OUT/data64" ] || dynamo collect pusht --episodes 100 --image-size 64 --seed 0 --workers 1 --out "$OUT/data64"
[ -d "$OUT/data120" ] || dynamo collect pusht --episodes 120 --image-size 64 --seed 0 --workers 1 --out "$OUT/data120"
if [ "$LANE" = dynamo ]; then
  R=$OUT/runs/dynamo40$SFX     # the paper's 40 epochs, 64 windows a step as segments of 16 frames (resumable)
  args=(--data "$OUT/data64" --preset pusht --epochs 40 --set segment_len=16 --set ckpt_every=222 "${SEEDARG[@]}"
        --no-progress --out "$R")
  if [ ! -f "$R/encoder.safetensors" ]; then
    if [ -f "$R/ckpt/LATEST" ]; then dynamo pretrain "${args[@]}" --resume; else dynamo pretrain "${args[@]}"; fi
  fi
  ENC=$R; TAG=dynamo40$SFX
else
  ENC=random; [ "$PSEED" = 0 ] || ENC=random:$PSEED; TAG=random$SFX
fi
[ -f "$OUT/probe_$TAG.json" ] || dynamo probe --encoder "$ENC" --data "$OUT/data64" --json | tail -1 > "$OUT/probe_$TAG.json"
for v in $VARIANTS; do
  P=vqbet6k_n${NOISE}_${TAG}_$v
  extra=(); [ "$v" = proprio ] && extra=(--proprio 2)
  [ -f "$OUT/$P/policy.json" ] || dynamo train-policy --data "$OUT/data64" --encoder "$ENC" --policy vqbet \
      --steps 6000 --set input_noise="$NOISE" "${extra[@]}" --out "$OUT/$P" --no-progress
  [ -f "$OUT/offline_$P/report.json" ] || dynamo eval-offline --policy "$OUT/$P" --data "$OUT/data120" --holdout 20 \
      --out "$OUT/offline_$P" --no-plots --no-progress
  for s in 0 1 2; do
    [ -f "$OUT/eval_${P}_s$s.json" ] || dynamo eval --policy "$OUT/$P" --episodes "$EPS" --seed $s --workers 1 \
        --out "$OUT/eval_${P}_s$s.json" --no-progress
  done
done
