#!/usr/bin/env bash
# Re-check every claim of the docs from this checkout, cheapest tier first.
#   tier 1  pytest: conventions on paper, renders, every script at smoke size, the README's
#           generated tables against the tracked JSON, every prose number against its named
#           source (tools/claims.py)
#   tier 2  the runs/ <-> methods.py claims; re-run the classical baselines on data/ and
#           compare with runs/*/metrics.json; recompute the out/*.json analyses, the
#           robustness table (first 200 val images per column) and the seed-11 hold-out
#   tier 3  the claims again; re-score every tracked checkpoint through PyTorch and ONNX
#           Runtime; predict.py on the val split saved as PNG files
# Missing renders are generated first (the generator is deterministic, so they are the
# images the tracked numbers were measured on). Timings are printed, never asserted.
# The wall time of each tier is in out/step_times.json ("verify_s", "verify tier N").
#
#   ./verify.sh              all tiers, regenerating data/ when missing
#   ./verify.sh --no-data    tier 1 only; lists what it did NOT check (tiers 2-3 and each
#                            skipped tier-1 test with its reason) and exits 3 ("partial")
#   ./verify.sh --record-time   also write the wall times into the tracked out/step_times.json
# Exit status: 0 all checked claims hold, 3 --no-data and tier 1 passed (partial: not a pass),
# other non-zero when something failed (pytest's 5, "no tests", too).
set -euo pipefail
cd "$(dirname "$0")"
no_data=0 record=0
for a in "$@"; do
  case "$a" in
    --no-data) no_data=1 ;;
    --record-time|--record-times) record=1 ;;
    -h|--help) sed -n '2,21p' "$0"; exit 0 ;;
    *) echo "verify.sh: unknown option $a (see --help)" >&2; exit 2 ;;
  esac
done
# Both change the numbers: the GL backend decides which rasteriser draws the images, the
# thread count the summation order in BLAS kernels.
export MUJOCO_GL="${MUJOCO_GL:-egl}"
export VERIFY_THREADS="${VERIFY_THREADS:-2}"
export OMP_NUM_THREADS="$VERIFY_THREADS" MKL_NUM_THREADS="$VERIFY_THREADS"
# progress bars redraw in place on a terminal; in a log (CI) they would be thousands of lines
[ -t 1 ] || export TQDM_DISABLE=1
. ./setup.sh
# data/ first (when wanted), so that the few tier-1 tests that compare against the full val
# split run too instead of skipping
if [ "$no_data" = 0 ]; then
  quick=" $(python -c "import common; print(*common.quick_regimes())") "
  for r in $(python -c "import common; print(*common.REGIMES)"); do
    if [[ "$quick" == *" $r "* ]]; then
      # pbr (path-traced, ~3 img/s): this commit's sample of its val set (Regime.quick_val
      # images, infra.quick_sample) unless the full set is there; gen_dataset.py does
      # nothing when data/ already holds either. Tiers 2 and 3 check the tracked runs on it
      python gen_dataset.py --regime "$r" --quick --workers 2 --no-progress
    elif ! python -c "import sys, common; common.load_split('$r', 'train'); common.load_split('$r', 'val')" 2>/dev/null; then
      echo "== data/$r missing or incomplete: python gen_dataset.py --regime $r"
      python gen_dataset.py --regime "$r" --workers 2
    fi
  done
  # tier 2 recomputes the README's robustness table (the first 200 val images of every
  # column) and the hold-out table (seed 11): their renders, when missing
  if ! python -c "import sys, common; from analyses import robustness; [common.load_split(c, 'val') for c in robustness.columns()]" 2>/dev/null; then
    echo "== data/robust missing or incomplete: python gen_dataset.py --variant all --n-val 200"
    python gen_dataset.py --variant all --n-val 200 --workers 2
  fi
  # tier 2 re-fits the pbr-train analyses (gamma_estimate, pbr_breakdown) on pbr train's
  # first 40 images (tools/analysis_checks.py): the quick start renders no pbr train at all
  if ! python -c "import sys, common; common.load_split('pbr', 'train', 'data/pbrtrain40')" 2>/dev/null; then
    echo "== data/pbrtrain40 missing: python gen_dataset.py --regime pbr --n 40 --n-val 1 --data data/pbrtrain40"
    python gen_dataset.py --regime pbr --n 40 --n-val 1 --data data/pbrtrain40 --workers 2
  fi
  # ... and the detection hold-out's first images (seed 17, field and its nocube twin) and the
  # other camera's render (seed 3852), which tools/analysis_checks.py re-scores a subset of
  if ! python -c "import sys, common; [common.load_split(r, 'val', 'data/holdout17') for r in ('field', 'nocube')]" 2>/dev/null; then
    echo "== data/holdout17 missing: python gen_dataset.py --regime field / --variant nocube --seed 17 --n 1 --n-val 1000 --data data/holdout17"
    python gen_dataset.py --regime field --seed 17 --n 1 --n-val 1000 --data data/holdout17 --workers 2
    python gen_dataset.py --variant nocube --seed 17 --n 1 --n-val 1000 --data data/holdout17 --workers 2
  fi
  if ! python -c "import sys, common; common.load_split('field', 'val', 'data/camera3852', camera=common.DATASET_CAMERA)" 2>/dev/null; then
    echo "== data/camera3852 missing: python gen_dataset.py --regime field --seed 3852 --n 1 --n-val 600 --data data/camera3852 --camera cameras/low_wide.json"
    python gen_dataset.py --regime field --seed 3852 --n 1 --n-val 600 --data data/camera3852 --camera cameras/low_wide.json --workers 2
  fi
  # the renderer hold-outs with a tracked table (analyses/renderer_holdout.py): this
  # commit's sample of each one's images, re-scored in tier 2
  python -c "from analyses import renderer_holdout as h
for r, o in h.HOLDOUTS.items():
    if h.paths(r)[0].exists(): print(r, o.seed, o.n, o.sample_n)" | while read -r hr hs hn hk; do
    python gen_dataset.py --regime "$hr" --quick --quick-n "$hk" --seed "$hs" --n-val "$hn" \
        --data "data/holdout_$hr" --workers 2 --no-progress </dev/null; done
  for r in hard field; do
    if ! python -c "import sys, common; common.load_split('$r', 'val', 'data/holdout11')" 2>/dev/null; then
      echo "== data/holdout11/$r missing: python gen_dataset.py --regime $r --seed 11 --n 1 --n-val 2000 --data data/holdout11"
      python gen_dataset.py --regime "$r" --seed 11 --n 1 --n-val 2000 --data data/holdout11 --workers 2
    fi
  done
fi
echo "== tier 1: pytest (MUJOCO_GL=$MUJOCO_GL, threads=$VERIFY_THREADS)"
if [ "$no_data" = 1 ]; then
  # a partial check must not look like a pass: -rs lists every skipped test with its reason
  # (mostly "needs data/..."), and the exit status is 3, not 0
  log=$(mktemp)
  trap 'rm -f "$log"' EXIT
  python -m pytest -q -p no:cacheprovider -rs | tee "$log"
  n_skip=$(awk '/^SKIPPED \[[0-9]+\]/ {gsub(/[][]/, "", $2); n += $2} END {print n + 0}' "$log")
  rm -f "$log"
  echo "=================================================================================="
  echo "== verify.sh --no-data: PARTIAL CHECK, NOT A PASS (exit 3). NOT checked:"
  echo "==   tier 2 (claims vs runs/, classical baselines re-run, out/*.json recomputed)"
  echo "==   tier 3 (every tracked checkpoint re-scored through PyTorch and ONNX Runtime)"
  echo "==   $n_skip tier-1 test(s) skipped, each named in pytest's SKIPPED lines above"
  echo "== run ./verify.sh, or generate data/ first with"
  for r in $(python -c "import common; print(*common.REGIMES)"); do
    echo "==   python gen_dataset.py --regime $r"
  done
  echo "=================================================================================="
  exit 3
fi
record_time() {  # name seconds [top]: data/step_times.json always, out/ with --record-time
  python -c "from infra.stamps import step_cli; step_cli()" time data/step_times.json "$@"
  if [ "$record" = 1 ]; then python -c "from infra.stamps import step_cli; step_cli()" time out/step_times.json "$@"; fi
}
t=$SECONDS
python -m pytest -q -p no:cacheprovider
record_time "verify tier 1" "$((SECONDS - t))"
echo "== tier 2: claims, classical baselines re-run on data/, analyses and tables recomputed"
t=$SECONDS
python tools/check_claims.py --tier 2
record_time "verify tier 2" "$((SECONDS - t))"
echo "== tier 3: claims, tracked checkpoints re-scored through PyTorch and ONNX Runtime"
t=$SECONDS
python tools/check_claims.py --tier 3 --threads "$VERIFY_THREADS"
record_time "verify tier 3" "$((SECONDS - t))"
# the whole command, setup.sh and any rendering included: the figure the quick start states
record_time verify_s "$SECONDS" top
if [ "$record" = 1 ]; then
  python -m tools.claims --write     # the docs' time figures follow the times just recorded
fi
echo "== verify.sh: all tiers passed in $SECONDS s"
