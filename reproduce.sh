#!/usr/bin/env bash
# Run the whole pipeline in order, from nothing to the report.
#   ./reproduce.sh             everything, training included (~45 min on 2 cores)
#   ./reproduce.sh --no-train  re-use the tracked checkpoints in runs/ (~3 min)
#   ./reproduce.sh --force     redo every step even when its output is up to date
#   ./reproduce.sh --list      print the steps (name|seconds|output|inputs -- command), run none
# A step is skipped when its output exists and is newer than every input. Outputs are
# written under temporary names and renamed when complete, so an interrupted step is simply
# redone on the next call. Re-running rewrites runs/ with this machine's measurements:
# `git diff runs/` then shows what moved (latency will; accuracy should not).
set -euo pipefail
cd "$(dirname "$0")"
train=1 force=0 list=0
for a in "$@"; do
  case "$a" in
    --no-train) train=0 ;;
    --force) force=1 ;;
    --list) list=1 ;;
    -h|--help) sed -n '2,11p' "$0"; exit 0 ;;
    *) echo "reproduce.sh: unknown option $a (see --help)" >&2; exit 2 ;;
  esac
done
export MUJOCO_GL="${MUJOCO_GL:-egl}"
. ./setup.sh

# name | expected seconds on this 2-core machine | output | inputs... -- command...
# Regimes come from common.REGIMES and the method runs from methods.py (its `steps`
# command), so a new regime or method needs no edit here.
steps=()
add() { steps+=("$*"); }
regimes=$(python -c "import common; print(*common.REGIMES)")
for r in $regimes; do
  add "generate $r|60|data/$r/meta.json|gen_dataset.py scene.xml common.py -- python gen_dataset.py --regime $r"
done
for r in $regimes; do
  add "label check $r|3|out/labels_$r.png|view_dataset.py data/$r/meta.json -- python view_dataset.py --regime $r"
done
method_steps=$(python methods.py steps $([ "$train" = 1 ] && echo --train))
while IFS= read -r line; do add "$line"; done <<<"$method_steps"
add "v3 residuals|20|out/v3_residuals.json|v3_residuals.py baseline_v3.py data/hard/meta.json -- python v3_residuals.py"
add "half-pixel check|15|out/half_pixel_check.json|half_pixel_check.py baseline_cv.py baseline_v2.py data/easy/meta.json data/hard/meta.json -- python half_pixel_check.py"
add "yaw snap check|3|out/yaw_snap_check.json|yaw_snap_check.py baseline_cv.py runs/cv_sat_hard/metrics.json -- python yaw_snap_check.py"
add "field breakdown|3|out/field_breakdown.json|field_breakdown.py ablation.py methods.py runs data/field/meta.json -- python field_breakdown.py"
add "report|3|out/results.md|report.py methods.py runs -- python report.py --readme"
add "figures|10|out/error_cdf.png|plot_results.py report.py runs data/hard/meta.json -- python plot_results.py"
if [ "$list" = 1 ]; then
  for s in "${steps[@]}"; do echo "$s"; done
  exit 0
fi

up_to_date() {  # output input...: output exists and is newer than every input file
  local out=$1; shift
  [ -e "$out" ] || return 1
  local f
  for f in "$@"; do
    if [ -d "$f" ]; then
      [ -z "$(find "$f" -newer "$out" -type f -name '*.json' -print -quit)" ] || return 1
    elif [ -e "$f" ] && [ "$f" -nt "$out" ]; then
      return 1
    fi
  done
}

remaining=0
for s in "${steps[@]}"; do IFS='|' read -r _ secs _ _ <<<"$s"; remaining=$((remaining + secs)); done
t_all=$SECONDS i=0
for s in "${steps[@]}"; do
  i=$((i + 1))
  IFS='|' read -r name secs out rest <<<"$s"
  inputs=${rest%% -- *} cmd=${rest#* -- }
  remaining=$((remaining - secs))
  # shellcheck disable=SC2086
  if [ "$force" = 0 ] && up_to_date "$out" $inputs; then
    printf '[%2d/%d] %-24s up to date (%s)\n' "$i" "${#steps[@]}" "$name" "$out"
    continue
  fi
  printf '[%2d/%d] %-24s running: %s\n' "$i" "${#steps[@]}" "$name" "$cmd"
  t=$SECONDS
  $cmd
  printf '[%2d/%d] %-24s done in %d s; about %d min of steps left at most\n' \
    "$i" "${#steps[@]}" "$name" "$((SECONDS - t))" "$(((remaining + 59) / 60))"
done
echo "reproduce.sh: finished in $(((SECONDS - t_all) / 60)) min $(((SECONDS - t_all) % 60)) s;" \
     "results in out/results.md and README.md, pictures in out/"
