#!/bin/bash
# usage: bash benchmarks/terms_plans.sh TREE OUTDIR  -- compile the six tasks with TREE
# on world cases (variant 2, seed 3); cases and skills made once in $CASES (default
# /tmp/strep-plan-cases) by $ACQUIRE_TREE (default TREE), so two trees compile the same skills.
TREE=$(realpath $1); OUT=$2; W=${CASES:-/tmp/strep-plan-cases}; ACQ=$(realpath ${ACQUIRE_TREE:-$1})
PY=${PYTHON:-python}
S() { PYTHONPATH=$1 "$PY" -P -c "import sys; from strep.cli import main; sys.exit(main())" "${@:2}"; }
mkdir -p $W $OUT
for t in apple_placement bar_tapping bottle_placement drawer_matching microwave_opening table_wiping; do
  [ -f $W/case_$t/truth.json ] || S $ACQ world $t -o $W/case_$t --variant 2 --seed 3 >/dev/null
  [ -f $W/skill_$t/skill.yaml ] || S $ACQ acquire $W/case_$t/source -o $W/skill_$t >/dev/null
  rm -rf $OUT/scene_$t; cp -r $W/case_$t/deploy $OUT/scene_$t; rm -f $OUT/scene_$t/deployment.yaml
  S $TREE compile $W/skill_$t $OUT/scene_$t -o $OUT/$t -q --no-plots --no-timings; echo "$t exit $?"
done
