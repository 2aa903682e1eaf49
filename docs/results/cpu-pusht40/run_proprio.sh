#!/usr/bin/env bash
# issue 11: kNN (1-NN, 12-action chunks, the pusht preset) with and without the agent position (proprio_share 0.5),
# random init vs DynaMo at 40 epochs; 3 eval seeds x 20 rollouts. Usage: run_proprio.sh NAME ENCODER (random; /work/exp/long/runs/dynamo40)
set -u
D=/work/exp/data/pusht64; O=/work/exp/prop; mkdir -p $O
name=$1; enc=$2
probe() { [ -s $O/probe_$name.json ] || dynamo probe --encoder $enc --data $D --json 2>/dev/null | tail -1 > $O/probe_$name.json; }
evals() { tag=$1; shift
  P=$O/pol/knn_${name}_$tag
  [ -f $P/policy.json ] || dynamo train-policy --encoder $enc --data $D --policy knn --env pusht --out $P --no-progress "$@" > $O/knn_${name}_$tag.log 2>&1
  for s in 0 1 2; do
    [ -s $O/eval_${name}_${tag}_s$s.json ] || dynamo eval --policy $P --env pusht --episodes 20 --seed $s --workers 1 --no-progress --json 2>/dev/null | grep '^{' | tail -1 > $O/eval_${name}_${tag}_s$s.json
    echo "$name $tag s$s $(date +%T) $(cut -c1-160 $O/eval_${name}_${tag}_s$s.json)"
  done; }
evals plain
evals proprio --proprio 2 --set proprio_share=0.5
probe
echo "done $name $(date +%T)"
