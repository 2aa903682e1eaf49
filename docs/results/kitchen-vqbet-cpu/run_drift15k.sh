#!/usr/bin/env bash
# Where the 40-epoch pixel policies and the state row's head leave the demos (issue 21; the pixel rows complete more
# tasks than the state row at the same held-out action error): benchmarks/rollout_drift.py on each, 10 episodes at
# evaluation seed 0, the policies' own temperature (0.1), the distance in the env's z-scored state against the 100
# DART demos (without the kettle's quaternion, dims 26-29, as drift/ before). Two lanes at one thread each.
set -euo pipefail
H=$(cd "$(dirname "$0")" && pwd); ROOT=$(cd "$H/../../.." && pwd)
OUT=${OUT:-/work/exp/kitchen}
export OMP_NUM_THREADS=1
drift() {  # policy folder name -> drift/<name>_t01.{txt,json}
  [ -f "$H/drift/$1_t01.json" ] || python "$ROOT/benchmarks/rollout_drift.py" "$OUT/$1" "$OUT/data100s_n01" \
      --episodes 10 --seed 0 --ignore 26-29 --json "$H/drift/$1_t01.json" > "$H/drift/$1_t01.txt"
}
(drift vqbet_state_n01_s6000; drift vqbet_px_dynamo15k_plain) &
(drift vqbet_px_dynamo15k_proprio; drift vqbet_px_random_proprio) &
wait
