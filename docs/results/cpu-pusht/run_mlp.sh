#!/usr/bin/env bash
# issue 11 item 4: the calibrated MLP (the new Push-T default: pusht-state row, 32k steps) on random / DynaMo / state
set -u
D=/work/exp/data/pusht64; O=/work/exp/pt4; mkdir -p $O/pol
for s in 0 1 2; do for pair in "dynamo /work/exp/long/runs/dynamo" "random random"; do
  set -- $pair; name=$1; enc=$2; P=$O/pol/mlp_${name}_s$s
  [ -f $P/policy.json ] || dynamo train-policy --encoder $enc --data $D --policy mlp --env pusht --seed $s --out $P --no-progress > $O/mlp_${name}_s$s.log 2>&1
  [ -s $O/evalmlp_${name}_s$s.json ] || dynamo eval --policy $P --env pusht --episodes 20 --seed $s --workers 1 --no-progress --json 2>/dev/null | grep '^{' | tail -1 > $O/evalmlp_${name}_s$s.json
  echo "mlp $name s$s $(date +%T) $(cut -c1-160 $O/evalmlp_${name}_s$s.json)"
done; done
