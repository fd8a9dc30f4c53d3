#!/bin/bash
# usage: bash benchmarks/registry_plans.sh TREE OUT  -- per task of the six: a world case
# (variant 1, seed 0), acquire and compile, all with the source tree TREE (so acquisition
# is compared too); then python benchmarks/compare_plan_json.py OUT_BEFORE OUT_AFTER.
TREE=$(realpath $1); OUT=$2
S() { PYTHONPATH=$TREE python -P -c "import sys; from strep.cli import main; sys.exit(main())" "$@"; }
mkdir -p $OUT
for T in apple_placement bottle_placement bar_tapping drawer_matching microwave_opening table_wiping; do
  C=$OUT/$T; rm -rf $C; mkdir -p $C
  S world $T -o $C/case --variant 1 --seed 0 >/dev/null 2>&1 || echo "$T world failed"
  S acquire $C/case/source -o $C/skill >/dev/null 2>&1 || echo "$T acquire failed"
  S compile $C/skill $C/case/deploy -o $C/plan -q --no-plots --no-timings > $C/compile.log 2>&1
  echo "$T compile rc=$?"
done
