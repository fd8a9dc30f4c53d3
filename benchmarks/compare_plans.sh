#!/bin/bash
# Compile outputs of two strep trees, byte for byte: are the plans unchanged?
#
#   bash benchmarks/compare_plans.sh OLD_TREE NEW_TREE [WORK]
#
# Cases (made in WORK when missing): the bundled bottle example and microwave_opening,
# table_wiping, drawer_matching at variant 2, seed 3; skills acquired by NEW_TREE. Per
# task: a first compile (fresh scene copy without deployment.yaml: adapt runs inside)
# with each tree, then a recompile with each tree on the OLD tree's binding; `cmp` of
# trajectory.npz (--no-plots --no-timings). Also checks that NEW_TREE left its scene copy
# without a deployment.yaml.
set -u
OLD=$(realpath "$1"); NEW=$(realpath "$2"); WORK=${3:-$(mktemp -d)}
PY=${PYTHON:-python}
S() { PYTHONPATH=$1 "$PY" -P -c "import sys; from strep.cli import main; sys.exit(main())" "${@:2}"; }
mkdir -p "$WORK"; cd "$WORK"
[ -d case_bottle_placement ] || cp -r "$NEW/examples/bottle_placement" case_bottle_placement
for t in microwave_opening table_wiping drawer_matching; do
  [ -f case_$t/truth.json ] || S "$NEW" world $t -o case_$t --variant 2 --seed 3 >/dev/null
done
for t in bottle_placement microwave_opening table_wiping drawer_matching; do
  [ -f skill_$t/skill.yaml ] || S "$NEW" acquire case_$t/source -o skill_$t >/dev/null
  rm -rf id_$t; mkdir -p id_$t
  cp -r case_$t/deploy id_$t/scene_old; rm -f id_$t/scene_old/deployment.yaml
  cp -r id_$t/scene_old id_$t/scene_new
  S "$OLD" compile skill_$t id_$t/scene_old -o id_$t/old_first -q --no-plots --no-timings; a=$?
  S "$NEW" compile skill_$t id_$t/scene_new -o id_$t/new_first -q --no-plots --no-timings; b=$?
  cp -r id_$t/scene_old id_$t/scene_bound   # holds the old tree's binding now
  S "$OLD" compile skill_$t id_$t/scene_bound -o id_$t/old_re -q --no-plots --no-timings; c=$?
  S "$NEW" compile skill_$t id_$t/scene_bound -o id_$t/new_re -q --no-plots --no-timings; d=$?
  f=$(cmp -s id_$t/old_first/trajectory.npz id_$t/new_first/trajectory.npz && echo identical || echo DIFFERENT)
  r=$(cmp -s id_$t/old_re/trajectory.npz id_$t/new_re/trajectory.npz && echo identical || echo DIFFERENT)
  w=$([ -e id_$t/scene_new/deployment.yaml ] && echo "WROTE deployment.yaml" || echo untouched)
  echo "$t: exit old/new first $a/$b, recompile $c/$d; first compile: $f; recompile: $r; new tree's scene: $w"
done
