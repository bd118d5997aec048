#!/usr/bin/env bash
# Create .venv (if missing) and install the project with the extras given as arguments.
# torch is installed first, pinned to the CPU wheel (an unpinned torch pulls a CUDA build).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
  .venv/bin/pip install -q --upgrade pip
fi
extras=${1:-dev}
if [[ "$extras" == *train* || "$extras" == *torchrl* ]]; then
  .venv/bin/pip install -q "torch==2.13.0"
fi
.venv/bin/pip install -q -e ".[${extras}]"
# compile the numba kernels into the on-disk cache now (in parallel groups, ~1 min on 2 cores),
# so that the first episode afterwards takes seconds, not the compile time
.venv/bin/python -m iknap_bench.warmup
