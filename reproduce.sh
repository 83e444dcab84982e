#!/usr/bin/env bash
# Run the whole pipeline in order, from nothing to the report.
#   ./reproduce.sh             everything, training included (each network's wall_time_s in
#                              its runs/*/metrics.json: 12-60 min per run on one core)
#   ./reproduce.sh --no-train  re-use the tracked checkpoints in runs/ (the quick start); pbr:
#                              a per-commit sample of 100 val images is rendered (its runs are
#                              not made; verify.sh checks the tracked ones on it)
#   ./reproduce.sh --force     redo every step even when its output is up to date
#   ./reproduce.sh --list      print the steps (name|seconds|output|inputs -- command), run none
#   ./reproduce.sh --record-times   also write the measured step times into the tracked
#                              out/step_times.json and rewrite the docs' time figures from it
#                              (python -m tools.claims --write): the README's estimates come
#                              from it
# A step is up to date when its output is what the step last wrote and its command and the
# contents of its inputs are unchanged (out/step_stamps.json; a dataset counts by its arrays;
# a step's inputs include every repo module its script imports, infra/stamps.py's step_inputs).
# On a fresh clone that means: the datasets are rendered (nothing else exists), and every
# later step is skipped when the renders are byte-identical to the ones the tracked runs were
# measured on. Where they differ (another CPU can rasterise differently), or after a code
# change, the affected steps re-run and rewrite runs/ and out/ with this machine's figures:
# `git diff` then shows what moved (timings will; accuracy should not). Outputs are written
# under temporary names and renamed when complete, so an interrupted step is redone.
# Every run's step times go to data/step_times.json (not tracked).
#   ./reproduce.sh --adopt     run nothing: record every existing output as made by the
#                              current inputs (for a maintainer whose outputs ./verify.sh has
#                              just re-checked; used once, when the stamps were introduced,
#                              to keep the idle-machine timings of the tracked runs)
set -euo pipefail
cd "$(dirname "$0")"
train=1 force=0 list=0 record=0 adopt=0
for a in "$@"; do
  case "$a" in
    --no-train) train=0 ;;
    --force) force=1 ;;
    --list) list=1 ;;
    --record-times|--record-time) record=1 ;;
    --adopt) adopt=1 ;;
    -h|--help) sed -n '2,25p' "$0"; exit 0 ;;
    *) echo "reproduce.sh: unknown option $a (see --help)" >&2; exit 2 ;;
  esac
done
export MUJOCO_GL="${MUJOCO_GL:-egl}"
# progress bars redraw in place on a terminal; in a log they would be thousands of lines
[ -t 1 ] || export TQDM_DISABLE=1
. ./setup.sh

# name | expected seconds | output | inputs... -- command...
# Regimes come from common.REGIMES and the method runs from methods.py (its `steps`
# command), so a new regime or method needs no edit here. The expected seconds are replaced
# by the measured ones in out/step_times.json where it has the step.
steps=()
add() { steps+=("$*"); }
regimes=$(python -c "import common; print(*common.REGIMES)")
# the quick start's pbr sample is drawn from this commit (infra/quick_sample.py); the
# full mode renders the whole set and needs no seed
quick_seed=none
if [ "$train" = 0 ]; then
  quick_seed=$(python -c "from infra.processes import run_main; from infra.quick_sample import quick_sample_seed; run_main(lambda: print(quick_sample_seed()))")
fi
# A regime with a quick subset (regimes.Regime.quick_val: pbr, path-traced at ~3.4 img/s on
# both cores: its 12 000 + 2 000 images take about an hour, out/pbr_val_sha256.json) is
# rendered in full (and its runs made) only in the full mode; the quick start (--no-train)
# renders a per-commit sample of quick_val of its val images, on which verify.sh re-checks
# the tracked runs.
while IFS='|' read -r r q extra secs; do
  ins="gen_dataset.py regimes.py scene.xml common.py$extra"
  if [ "$train" = 0 ] && [ "$q" = 1 ]; then
    # a sample of the val set drawn from this commit (infra.quick_sample): the seed is in
    # the command, so a new commit re-renders it; its stamp and its label picture stay in
    # data/ (they change with the commit and the CPU; git status stays clean)
    add "generate $r (quick subset)|60|data/$r/meta.json|$ins -- python gen_dataset.py --regime $r --quick --quick-seed $quick_seed --workers 2"
  else
    add "generate $r|$secs|data/$r/meta.json|$ins -- python gen_dataset.py --regime $r --workers 2"
  fi
done < <(python -c "
import common
for r in common.REGIMES:
    g = common.get_regime(r)   # a Mitsuba regime also depends on its renderer (~2 img/s)
    print(r, int(bool(g.quick_val)), ' render_pbr.py responses.py regime_families/wild.py' if g.pbr else '', 3800 if g.pbr else 60, sep='|')")
quick=" $(python -c "import common; print(*common.quick_regimes())") "
for r in $regimes; do
  if [ "$train" = 0 ] && [[ "$quick" == *" $r "* ]]; then
    add "label check $r (quick subset)|3|data/labels_$r.png|view_dataset.py data/$r/meta.json -- python view_dataset.py --regime $r --out data/labels_$r.png"
  else
    add "label check $r|3|out/labels_$r.png|view_dataset.py data/$r/meta.json -- python view_dataset.py --regime $r"
  fi
done
method_steps=$(python methods.py steps $([ "$train" = 1 ] && echo --train))
while IFS= read -r line; do add "$line"; done <<<"$method_steps"
add "v3 residuals|20|out/v3_residuals.json|scene.xml data/hard/meta.json -- python analyses/v3_residuals.py"
add "half-pixel check|15|out/half_pixel_check.json|data/easy/meta.json data/hard/meta.json -- python analyses/half_pixel_check.py"
add "yaw snap check|3|out/yaw_snap_check.json|runs/cv_sat_hard/metrics.json -- python analyses/yaw_snap_check.py"
add "field breakdown|3|out/field_breakdown.json|runs data/field/meta.json -- python analyses/field_breakdown.py"
# the robustness columns (the first 200 val images each: all the table reads) and the
# seed-11 hold-out sets, then the two tables made from them (FINDINGS.md)
variants=$(python -c "import common; print(*common.VARIANTS)")
for v in $variants; do
  add "generate robust $v|5|data/robust/$v/meta.json|scene.xml -- python gen_dataset.py --variant $v --n-val 200 --workers 2"
done
for r in hard field; do
  add "generate holdout11 $r|20|data/holdout11/$r/meta.json|scene.xml -- python gen_dataset.py --regime $r --seed 11 --n 1 --n-val 2000 --data data/holdout11 --workers 2"
done
# no cube: field's scenes with the cube taken off the table (1 000 train images, on which
# analyses/detection.py chooses each method's threshold, and 2 000 val), then the detection table
add "generate nocube|30|data/nocube/meta.json|scene.xml -- python gen_dataset.py --variant nocube --workers 2"
robust_in=$(for c in $(python -c "from analyses import robustness; print(*robustness.columns())"); do
  python -c "import common, sys; print(common.regime_dir(sys.argv[1]).relative_to(common.ROOT) / 'meta.json')" "$c"; done | tr '\n' ' ')
add "robustness|160|out/robustness.json|methods.py runs $robust_in -- python analyses/robustness.py --readme --no-progress"
add "holdout|90|out/holdout.json|methods.py runs data/holdout11/hard/meta.json data/holdout11/field/meta.json -- python analyses/holdout.py --readme"
# another camera: field draws from another camera (cameras/low_wide.json), v3 given that file,
# none, and the file off by +-1 % (docs/predict.md, "Another camera")
add "generate camera3852 field|8|data/camera3852/field/meta.json|scene.xml cameras/low_wide.json -- python gen_dataset.py --regime field --seed 3852 --n 1 --n-val 600 --data data/camera3852 --camera cameras/low_wide.json --workers 2"
add "camera check|75|out/camera.json|methods.py runs cameras/low_wide.json data/camera3852/field/meta.json -- python analyses/camera_check.py --readme --no-progress"
if [ "$train" = 1 ]; then   # needs pbr's full set, which only the full mode renders
  add "renderers|300|out/renderers.json|methods.py runs data/hard/meta.json data/field/meta.json data/pbr/meta.json -- python analyses/renderers.py --readme"
  # camera augmentation: the camera-augmented recipe's seeds against the deployed ones on all three
  add "augment|60|out/augment.json|methods.py runs data/hard/meta.json data/field/meta.json data/pbr/meta.json -- python augment.py --score"
  # v3's pbr choices, on pbr train (the estimate response's prior, the blur bound)
  add "gamma check|300|out/gamma_estimate.json|data/pbr/meta.json data/hard/meta.json -- python analyses/gamma_check.py --no-progress"
  add "pbr breakdown|300|out/pbr_breakdown.json|data/pbr/meta.json -- python analyses/pbr_breakdown.py --no-progress"
  # the renderer hold-outs: fresh data seeds, scored once with the code frozen
  # (analyses/renderer_holdout.py HOLDOUTS)
  while read -r hr hs hn; do
    add "generate holdout $hr|180|data/holdout_$hr/$hr/meta.json|gen_dataset.py regimes.py render_pbr.py responses.py regime_families/wild.py scene.xml -- python gen_dataset.py --regime $hr --seed $hs --n 1 --n-val $hn --data data/holdout_$hr --workers 2"
    add "holdout $hr hashes|5|out/${hr}_seed${hs}_val_sha256.json|data/holdout_$hr/$hr/meta.json -- python gen_dataset.py --regime $hr --seed $hs --data data/holdout_$hr --hashes"
    add "$hr holdout|60|out/${hr}_holdout.json|methods.py runs data/holdout_$hr/$hr/meta.json -- python analyses/renderer_holdout.py --regime $hr --readme --no-progress"
  done < <(python -c "from analyses import renderer_holdout as h
for r, o in h.HOLDOUTS.items(): print(r, o.seed, o.n)")
fi
# v3's speed: its profile (old and new side by side) and the old-vs-new bench on its own
# seed-18 render; timings only, so the full mode alone makes them (the quick start keeps the
# tracked ones)
if [ "$train" = 1 ]; then
  for r in hard field; do
    add "generate bench18 $r|20|data/bench18/$r/meta.json|scene.xml -- python gen_dataset.py --regime $r --seed 18 --n 1 --n-val 500 --data data/bench18 --workers 2"
  done
  add "v3 profile|60|out/v3_profile.json|data/hard/meta.json data/field/meta.json runs/cnn_centre_field_n24k/model.onnx -- python analyses/v3_profile.py --readme --no-progress"
  add "bench v3|90|out/bench_v3.json|methods.py data/bench18/hard/meta.json data/bench18/field/meta.json runs/cnn_softargmax_hard_deploy/model.onnx runs/cnn_centre_field_n24k/model.onnx -- python analyses/bench_v3.py --readme --no-progress"
fi
add "detection|600|out/detection.json|methods.py runs data/field/meta.json data/nocube/meta.json -- python analyses/detection.py --readme --no-progress"
# the detection targets on a seed-17 field set and its nocube twin (renders nothing
# was chosen on: val prompted a change of v3's score), at the thresholds analyses/detection.py chose
add "generate holdout17 field|12|data/holdout17/field/meta.json|scene.xml -- python gen_dataset.py --regime field --seed 17 --n 1 --n-val 1000 --data data/holdout17 --workers 2"
add "generate holdout17 nocube|12|data/holdout17/nocube/meta.json|scene.xml -- python gen_dataset.py --variant nocube --seed 17 --n 1 --n-val 1000 --data data/holdout17 --workers 2"
add "detection holdout|180|out/detection_holdout.json|methods.py runs out/detection.json data/holdout17/field/meta.json data/holdout17/nocube/meta.json -- python analyses/detection_holdout.py --readme --no-progress"
add "report|3|out/results.md|methods.py runs out/renderers.json -- python report.py --readme"
add "figures|10|out/error_cdf.png|methods.py runs data/hard/meta.json -- python plot_results.py"

stamp() { python -c "from infra.stamps import step_cli; step_cli()" "$@"; }
expected() { stamp expected "$1" "$2"; }
if [ "$list" = 1 ]; then
  for s in "${steps[@]}"; do
    IFS='|' read -r name secs rest <<<"$s"
    echo "$name|$(expected "$name" "$secs")|$rest"
  done
  exit 0
fi

now() { date +%s.%N; }
since() { python -c "import sys; print(round(float(sys.argv[2]) - float(sys.argv[1]), 1))" "$1" "$(now)"; }
record_time() {  # name seconds [top]: data/step_times.json always, out/ with --record-times
  stamp time data/step_times.json "$@"
  if [ "$record" = 1 ]; then stamp time out/step_times.json "$@"; fi
}

mkdir -p data
if [ "$adopt" = 1 ]; then
  n=0
  for s in "${steps[@]}"; do
    IFS='|' read -r name _ out rest <<<"$s"
    inputs=${rest%% -- *} cmd=${rest#* -- }
    [ -e "$out" ] || { echo "[adopt] $name: no $out, left to run"; continue; }
    # shellcheck disable=SC2086
    stamp record "$name" "$cmd" "$out" $inputs && n=$((n + 1))
  done
  echo "reproduce.sh --adopt: $n of ${#steps[@]} steps recorded as up to date in out/step_stamps.json"
  exit 0
fi
remaining=0
exp_secs=()
for s in "${steps[@]}"; do
  IFS='|' read -r name secs _ <<<"$s"
  e=$(expected "$name" "$secs"); exp_secs+=("$e"); remaining=$((remaining + e))
done
i=0 ran=0
for s in "${steps[@]}"; do
  IFS='|' read -r name _ out rest <<<"$s"
  secs=${exp_secs[$i]}
  i=$((i + 1))
  inputs=${rest%% -- *} cmd=${rest#* -- }
  remaining=$((remaining - secs))
  # shellcheck disable=SC2086
  if [ "$force" = 0 ] && stamp check "$name" "$cmd" "$out" $inputs; then
    printf '[%2d/%d] %-24s up to date (%s)\n' "$i" "${#steps[@]}" "$name" "$out"
    continue
  fi
  printf '[%2d/%d] %-24s running: %s\n' "$i" "${#steps[@]}" "$name" "$cmd"
  t=$(now)
  $cmd
  took=$(since "$t")
  # shellcheck disable=SC2086
  stamp record "$name" "$cmd" "$out" $inputs
  record_time "$name" "$took"
  ran=$((ran + 1))
  printf '[%2d/%d] %-24s done in %s s; at most about %d min of steps left\n' \
    "$i" "${#steps[@]}" "$name" "$took" "$(((remaining + 59) / 60))"
done
# setup.sh included (SECONDS counts from the script's start); the quick start's figure is a
# run that found its steps as they were, not a forced one
total=$SECONDS
record_time "reproduce$([ "$train" = 0 ] && echo _no_train)$([ "$force" = 1 ] && echo _force)_s" "$total" top
if [ "$record" = 1 ]; then
  python -m tools.claims --write     # the docs' time figures follow the times just recorded
elif [ "$ran" -gt 0 ]; then
  # steps that re-ran may have re-measured timings the docs quote (latency, img/s, wall
  # minutes): those numbers follow their files; any other number that moved is the check's
  # to report (./verify.sh), so here it is a warning
  python -m tools.claims --write || echo "reproduce.sh: the docs' numbers above no longer match their sources; ./verify.sh fails until they do" >&2
fi
echo "reproduce.sh: finished in $((total / 60)) min $((total % 60)) s ($ran of ${#steps[@]} steps run," \
     "the rest up to date); results in out/results.md, docs/reproduce.md and README.md, pictures in out/"
