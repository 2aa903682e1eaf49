#!/usr/bin/env bash
set -u
D=/work/exp/data/pusht64; O=/work/exp/calib; mkdir -p $O
pol() { name=$1; shift
  [ -f $O/$name/policy.json ] || dynamo train-policy --encoder state --data $D --env pusht --out $O/$name --no-progress "$@" > $O/$name.train.log 2>&1
  [ -f $O/$name.e50.json ] || dynamo eval --policy $O/$name --env pusht --episodes 50 --seed 1 --workers 1 --no-progress --json 2>/dev/null | grep '^{' | tail -1 > $O/$name.e50.json
  echo "$name $(date +%T) $(cut -c1-200 $O/$name.e50.json)"; }
pol knn_state --policy knn --preset pusht-state
pol knn_k1_c8 --policy knn --preset pusht-state --set pred_horizon=8 --set action_horizon=8
pol knn_k1_c16 --policy knn --preset pusht-state --set pred_horizon=16 --set action_horizon=16
pol mlp_state32k --policy mlp --preset pusht-state --steps 32000
