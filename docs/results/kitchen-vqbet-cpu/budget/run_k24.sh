#!/usr/bin/env bash
# The kitchen state row at Push-T's and Block Pushing's prior budget: the `kitchen` default head (temperature 0.1)
# at 24,000 prior steps (4x the default) on the 100-demo DART store, 3 evaluation seeds x 50. Collects the store
# first (the other scripts here use it). As run it spelled the budget `--steps 24000`, the same setting as
# run_kvar.sh's `--set steps=24000`; the policy is vqbet_state_n01_24k either way.
set -euo pipefail
HERE=$(dirname "$(readlink -f "$0")")
cd /work/main
OUT=${OUT:-/work/exp/kitchen}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
D=$OUT/data100s_n01
[ -d "$D" ] || dynamo collect kitchen --episodes 100 --image-size 64 --seed 0 --state-only --set action_noise=0.1 \
    --workers 1 --no-progress --out "$D"
bash "$HERE/run_kvar.sh" "24k:steps=24000"
