#!/usr/bin/env bash
# the overfitting hypothesis: the MLP on embeddings with strong input noise and dropout, 8k steps
set -u
D=/work/exp/data/pusht64; O=/work/exp/pt4
for pair in "dynamo /work/exp/long/runs/dynamo" "random random"; do
  set -- $pair; name=$1; enc=$2; P=$O/pol/mlpreg_${name}_s0
  [ -f $P/policy.json ] || dynamo train-policy --encoder $enc --data $D --policy mlp --env pusht --steps 8000 --set input_noise=0.5 --set dropout=0.1 --seed 0 --out $P --no-progress > $O/mlpreg_${name}.log 2>&1
  [ -s $O/evalmlpreg_${name}_s0.json ] || dynamo eval --policy $P --env pusht --episodes 20 --seed 0 --workers 1 --no-progress --json 2>/dev/null | grep '^{' | tail -1 > $O/evalmlpreg_${name}_s0.json
  echo "mlpreg $name $(date +%T) $(cut -c1-160 $O/evalmlpreg_${name}_s0.json)"
done
