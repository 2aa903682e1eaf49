#!/usr/bin/env bash
# The kitchen state row against the prior budget: the `kitchen` default head (temperature 0.1) at each of STEPS prior
# steps on the 100-demo DART store, 3 evaluation seeds x 50 (run_k24.sh: 24,000 steps). As run it spelled the budget
# `--steps N`; `--set steps=N` (run_kvar.sh) is the same setting, so it is that script's variant "sN:steps=N".
set -euo pipefail
for ST in ${STEPS:-3000}; do bash "$(dirname "$(readlink -f "$0")")/run_kvar.sh" "s$ST:steps=$ST"; done
