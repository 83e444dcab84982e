#!/usr/bin/env bash
# Create .venv and install requirements.txt into it when missing or out of date, then the
# Ray extra (requirements-ray.txt: gen_dataset.py --ray), constrained by requirements.txt.
# Sourced by reproduce.sh, verify.sh and .ci/run; also runnable on its own: ./setup.sh
# On a fresh machine torch comes from the local wheel store, not the network.
# Strict mode only when run directly: sourced, it would leak into the caller's shell.
[ "${BASH_SOURCE[0]}" = "$0" ] && set -euo pipefail
_here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
_py="${PYTHON:-python3}"
_stamp="$_here/.venv/.requirements.installed"
if [ ! -x "$_here/.venv/bin/python" ]; then
  echo "[setup] creating .venv with $($_py --version 2>&1)" >&2
  "$_py" -m venv "$_here/.venv"
fi
if [ ! -f "$_stamp" ] || ! cmp -s "$_here/requirements.txt" "$_stamp"; then
  echo "[setup] installing requirements.txt into .venv" >&2
  _links=()
  # torch==2.13.0+cpu lies in the machine's local wheel store; PyPI only has CUDA builds
  [ -d /opt/wheels ] && _links=(--find-links /opt/wheels)
  "$_here/.venv/bin/python" -m pip install -q --disable-pip-version-check "${_links[@]}" \
      -r "$_here/requirements.txt" || { echo "[setup] pip install failed" >&2; return 1 2>/dev/null || exit 1; }
  "$_here/.venv/bin/python" -c "import torch, sys; sys.exit(0 if torch.version.cuda is None else 'a CUDA torch build was installed; this repo wants the CPU wheel')" \
      || { return 1 2>/dev/null || exit 1; }
  cp "$_here/requirements.txt" "$_stamp"
fi
# the Ray extra, with its own stamp (a change to requirements-ray.txt re-installs it). The
# constraint (-c requirements.txt) keeps numpy, torch and the rest at their pins; CI's Ray
# test (tests/test_ray.py) fails rather than skips when it is missing
_ray_stamp="$_here/.venv/.requirements-ray.installed"
if [ ! -f "$_ray_stamp" ] || ! cmp -s "$_here/requirements-ray.txt" "$_ray_stamp"; then
  echo "[setup] installing requirements-ray.txt (the Ray extra) into .venv" >&2
  _links=()
  [ -d /opt/wheels ] && _links=(--find-links /opt/wheels)
  "$_here/.venv/bin/python" -m pip install -q --disable-pip-version-check "${_links[@]}" \
      -r "$_here/requirements-ray.txt" -c "$_here/requirements.txt" \
      || { echo "[setup] pip install of requirements-ray.txt failed" >&2; return 1 2>/dev/null || exit 1; }
  cp "$_here/requirements-ray.txt" "$_ray_stamp"
fi
# the pbr regime's Mitsuba variant (llvm_ad_rgb) JIT-compiles through the system's libLLVM,
# and Dr.Jit 1.5 needs LLVM 16 or newer (15 fails on Mitsuba 3.9's kernels): Debian's
# libllvm19 when no such library is there and apt-get can install it (root)
if ! ldconfig -p 2>/dev/null | grep -qE 'libLLVM(-1[6-9]|-[2-9][0-9]|\.so\.(1[6-9]|[2-9][0-9]))'; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "[setup] installing libllvm19 (Debian) for Mitsuba's llvm variant" >&2
    { apt-get install -y -q --no-install-recommends libllvm19 >/dev/null 2>&1 \
      || { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q --no-install-recommends libllvm19 >/dev/null 2>&1; }; } \
      || echo "[setup] warning: no libLLVM >= 16; the pbr regime cannot render" >&2
  else
    echo "[setup] warning: no libLLVM >= 16 (apt-get install libllvm19); the pbr regime cannot render" >&2
  fi
fi
# shellcheck disable=SC1091
. "$_here/.venv/bin/activate"
