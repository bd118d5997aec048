#!/usr/bin/env bash
# Create .venv (if missing) and install the project with the extras given as arguments.
# torch is installed first, pinned to the CPU wheel (an unpinned torch pulls a CUDA build).
# Every step says what it does before it starts; pip shows what it downloads and installs.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
extras=${1:-dev}
t0=$SECONDS
step() { echo "[setup $1] $2 (at $((SECONDS - t0)) s)"; }
# pip's "Requirement already satisfied" lines say nothing on a re-run; everything else shows
pipi() { .venv/bin/pip install --progress-bar off "$@" 2>&1 | { grep --line-buffered -v '^Requirement already satisfied' || true; }; }
if [ ! -x .venv/bin/python ]; then
  step 1/4 "creating .venv with $PY"
  "$PY" -m venv .venv
  pipi --upgrade pip
else
  step 1/4 ".venv exists: reusing it"
fi
if [[ "$extras" == *train* || "$extras" == *torchrl* ]]; then
  step 2/4 "installing torch 2.13.0 (CPU wheel; a download of ~200 MB on a fresh machine)"
  pipi "torch==2.13.0"
else
  step 2/4 "no torch needed for the extras [$extras]"
fi
step 3/4 "installing iknap-env[$extras] (editable) and its dependencies"
pipi -e ".[${extras}]"
# compile the numba kernels into the on-disk cache now (in parallel groups, ~1 min on 2 cores),
# so that the first episode afterwards takes seconds, not the compile time
step 4/4 "compiling the numba kernels into the cache (about a minute on a fresh clone; it prints each stage)"
.venv/bin/python -m iknap_bench.warmup
echo "[setup] done in $((SECONDS - t0)) s"
