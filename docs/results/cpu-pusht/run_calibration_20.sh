#!/usr/bin/env bash
# issue 11 item 3: the state row at a CPU policy budget (Push-T 64 px, 100 demos), 20 rollouts each
set -u
D=/work/exp/data/pusht64; O=/work/exp/calib; mkdir -p $O
pol() { name=$1; shift
  [ -f $O/$name/policy.json ] || (time dynamo train-policy --encoder state --data $D --env pusht --out $O/$name --no-progress "$@") > $O/$name.train.log 2>&1
  [ -f $O/$name.eval.json ] || (time dynamo eval --policy $O/$name --env pusht --episodes 20 --workers 2 --no-progress --json) > $O/$name.eval.log 2>&1 && tail -1 $O/$name.eval.log > $O/$name.eval.json
  echo "$name $(date +%T) $(cat $O/$name.eval.json | cut -c1-300)"; }
pol knn_state --policy knn --preset pusht-state
pol mlp_state16k --policy mlp --preset pusht-state --steps 16000
pol mlp_state32k --policy mlp --preset pusht-state --steps 32000
