#!/usr/bin/env bash
# the user's path without --env: a Push-T store collected by dynamo collect (96 px, seed 100), a kNN policy on the
# state trained with and without --env pusht, each evaluated over the same 20 episodes
set -euo pipefail
export OMP_NUM_THREADS=1
[ -d data96 ] || dynamo collect pusht --episodes 100 --image-size 96 --seed 100 --workers 1 --out data96 --no-progress
for v in noenv env; do
  E=(); [ "$v" = env ] && E=(--env pusht)
  [ -f knn_$v/policy.json ] || dynamo train-policy --encoder state --data data96 --policy knn "${E[@]}" --out knn_$v --no-progress 2>&1 | tee train_$v.log
  [ -f eval_$v.summary.json ] || dynamo eval --policy knn_$v --env pusht --episodes 20 --workers 1 --out eval_$v.json --no-progress --json | tail -1 > eval_$v.summary.json
done
