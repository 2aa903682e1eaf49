#!/usr/bin/env bash
# The commands of run_pixels.sh as a job queue for two cores (how the 2026-12-21 pixel column ran): start it twice,
# `bash px_queue.sh &; bash px_queue.sh &`. Each worker takes the first job in JOBS whose inputs exist and that no
# other worker has claimed (mkdir claims/NAME), so the DynaMo pretraining and the random-init heads run side by
# side and the evaluations fill both cores. A job is skipped when its output exists, as in run_pixels.sh.
set -uo pipefail
OUT=${OUT:-/work/exp/kitchen}
EPS=${EPS:-50}
STEPS=${STEPS:-3000}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
D=$OUT/px110_n01; T=$OUT/px100_n01; R=$OUT/runs/dynamo_px_n01
mkdir -p "$OUT/claims" "$OUT/logs"
[ -d "$T" ] || { echo "run run_pixels.sh's collection first ($D, $T)"; exit 1; }

enc() { [ "$1" = dynamo ] && echo "$R" || echo random; }
pol() { echo "$OUT/vqbet_px_$1_$2"; }
# name | input that must exist | output that marks it done
JOBS=(
  "pre_dynamo||$R/encoder.safetensors"
  "head_random_plain||$(pol random plain)/policy.json"
  "probe_dynamo|$R/encoder.safetensors|$OUT/probe_px_dynamo.json"
  "head_dynamo_plain|$R/encoder.safetensors|$(pol dynamo plain)/policy.json"
)
for s in 0 1 2; do
  for v in plain proprio; do
    for t in random dynamo; do
      [ $s = 0 ] && JOBS+=("off_${t}_$v|$(pol $t $v)/policy.json|$OUT/offline_vqbet_px_${t}_$v/report.json")
      JOBS+=("eval_${t}_${v}_s$s|$(pol $t $v)/policy.json|$OUT/eval_vqbet_px_${t}_${v}_s$s.json")
    done
    if [ $s = 0 ] && [ $v = plain ]; then
      JOBS+=("head_random_proprio||$(pol random proprio)/policy.json")
      JOBS+=("head_dynamo_proprio|$R/encoder.safetensors|$(pol dynamo proprio)/policy.json")
    fi
  done
done

run() {  # the command of one job, as in run_pixels.sh
  local name=$1 kind t v s
  kind=${name%%_*}; t=$(echo "$name" | cut -d_ -f2); v=$(echo "$name" | cut -d_ -f3); s=${name##*_s}
  case $kind in
    pre)   local args=(--data "$T" --preset kitchen --steps "$STEPS" --batch-size 64 --set segment_len=16
                       --set ckpt_every=100 --no-progress --out "$R")
           if [ -f "$R/ckpt/LATEST" ]; then dynamo pretrain "${args[@]}" --resume; else dynamo pretrain "${args[@]}"; fi ;;
    probe) dynamo probe --encoder "$R" --data "$T" --json | tail -1 > "$OUT/probe_px_dynamo.json.partial" \
             && mv "$OUT/probe_px_dynamo.json.partial" "$OUT/probe_px_dynamo.json" ;;
    head)  local extra=(); [ "$v" = proprio ] && extra=(--proprio 9)
           dynamo train-policy --data "$T" --encoder "$(enc "$t")" --policy vqbet --env kitchen --steps 6000 "${extra[@]}" \
             --out "$(pol "$t" "$v")" --no-progress ;;
    off)   dynamo eval-offline --policy "$(pol "$t" "$v")" --data "$D" --holdout 10 \
             --out "$OUT/offline_vqbet_px_${t}_$v" --no-plots --no-progress ;;
    eval)  dynamo eval --policy "$(pol "$t" "$v")" --env kitchen --episodes "$EPS" --seed "$s" --workers 1 \
             --out "$OUT/eval_vqbet_px_${t}_${v}_s$s.json" --no-progress ;;
  esac
}

while true; do
  pending=0; took=
  for j in "${JOBS[@]}"; do
    IFS='|' read -r name need done <<< "$j"
    [ -e "$done" ] && continue
    pending=1
    [ -z "$need" ] || [ -e "$need" ] || continue
    mkdir "$OUT/claims/$name" 2>/dev/null || continue
    took=$name; break
  done
  [ $pending = 0 ] && { echo "$(date +%T) all done"; exit 0; }
  if [ -n "$took" ]; then
    echo "$(date +%T) start $took"; t0=$SECONDS
    run "$took" > "$OUT/logs/$took.log" 2>&1; rc=$?
    echo "$(date +%T) end $took rc=$rc $((SECONDS - t0)) s"
  else
    sleep 20
  fi
done
