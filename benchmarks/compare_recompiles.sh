#!/bin/bash
# Are the plans of two strep trees the same, for a first compile AND a recompile into the
# same OUT_DIR (the path that reuses the binding, the grounding and the cached occupancy)?
#
#   bash benchmarks/compare_recompiles.sh OLD_TREE NEW_TREE WORK
#
# Cases (made in WORK when missing, skills acquired by NEW_TREE): the bundled bottle
# example, microwave_opening, table_wiping, drawer_matching at variant 2, seed 3. Per task
# and tree: a fresh scene copy without deployment.yaml, an empty STREP_CACHE_DIR, a first
# compile, then a recompile into the same OUT_DIR (--no-plots --no-timings, nice'd). Then
# `cmp` of trajectory.npz/.csv, joint_trajectory.json, deployment.yaml (whose `created`
# stamp differs), and benchmarks/compare_plan_json.py on plan.json. SIDES=after reruns
# only NEW_TREE against outputs of OLD_TREE kept in WORK; TASKS="t1 t2" a subset.
set -u
OLD=$(realpath "$1"); NEW=$(realpath "$2"); W=$3
PY=${PYTHON:-python}
S() { PYTHONPATH=$1 nice -n 10 "$PY" -P -c "import sys; from strep.cli import main; sys.exit(main())" "${@:2}"; }
mkdir -p "$W"; cd "$W"
[ -d case_bottle_placement ] || cp -r "$NEW/examples/bottle_placement" case_bottle_placement
for t in microwave_opening table_wiping drawer_matching; do
  [ -f case_$t/truth.json ] || S "$NEW" world $t -o case_$t --variant 2 --seed 3 >/dev/null
done
for t in ${TASKS:-bottle_placement microwave_opening table_wiping drawer_matching}; do
  [ -f skill_$t/skill.yaml ] || S "$NEW" acquire case_$t/source -o skill_$t --name $t >/dev/null
  for side in ${SIDES:-before after}; do
    tree=$OLD; [ "$side" = after ] && tree=$NEW
    rm -rf work_$side/$t; mkdir -p work_$side/$t
    cp -r case_$t/deploy work_$side/$t/scene; rm -f work_$side/$t/scene/deployment.yaml
    export STREP_CACHE_DIR=$W/work_$side/$t/cache
    for kind in first re; do
      S "$tree" compile skill_$t work_$side/$t/scene -o work_$side/$t/out -q --no-plots --no-timings
      echo "$t $side $kind: exit $?"
      rm -rf ${side}_$kind/$t; mkdir -p ${side}_$kind/$t; cp -r work_$side/$t/out ${side}_$kind/$t/plan
    done
  done
  for kind in first re; do
    for f in trajectory.npz trajectory.csv joint_trajectory.json; do
      if [ -e before_$kind/$t/plan/$f ] || [ -e after_$kind/$t/plan/$f ]; then
        cmp -s before_$kind/$t/plan/$f after_$kind/$t/plan/$f && r=identical || r=DIFFERENT
        echo "  $t $kind $f: $r"
      fi
    done
    d=$(diff before_$kind/$t/plan/deployment.yaml after_$kind/$t/plan/deployment.yaml | grep '^[<>]' | grep -vc 'created:')
    echo "  $t $kind deployment.yaml: $d differing lines besides 'created'"
  done
done
for kind in first re; do
  echo "plan.json ($kind):"
  PYTHONPATH=$NEW "$PY" "$NEW/benchmarks/compare_plan_json.py" "$W/before_$kind" "$W/after_$kind" "$OLD" "$NEW"
done
