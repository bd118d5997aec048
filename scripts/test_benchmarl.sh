#!/usr/bin/env bash
# The BenchMARL tests in their own venv, .venv-benchmarl (created if missing): benchmarl 1.5.2
# needs torchrl >= 0.10, < 0.12 and the main venv's [torchrl] extra pins 0.15, so the two cannot
# share one. Runs tests/policies/test_benchmarl.py and the docs/benchmarl.md recipe
# (tests/test_readme.py on that page); pytest arguments given here are passed on.
# scripts/test.sh calls it after the main suite; the numba cache (.numba_cache/) is shared.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
VENV=.venv-benchmarl
t0=$SECONDS
step() { echo "[benchmarl $1] $2 (at $((SECONDS - t0)) s)"; }
pipi() { "$VENV/bin/pip" install --progress-bar off "$@" 2>&1 | { grep --line-buffered -v '^Requirement already satisfied' || true; }; }
if [ ! -x "$VENV/bin/python" ]; then
  step 1/3 "creating $VENV with $PY"
  "$PY" -m venv "$VENV"
else
  step 1/3 "$VENV exists: reusing it"
fi
# torch first, pinned to the CPU wheel: an unpinned torch would pull a multi-GB CUDA build
step 2/3 "installing torch 2.13.0 (CPU wheel), then iknap-env[benchmarl] (editable) and pytest"
pipi "torch==2.13.0"
pipi -e ".[benchmarl]" "pytest>=8"
step 3/3 "running the BenchMARL tests"
export SDL_VIDEODRIVER=dummy
"$VENV/bin/python" -m pytest -p no:cacheprovider tests/policies/test_benchmarl.py \
  "tests/test_readme.py::test_every_code_block_is_run_by_a_test[docs/benchmarl.md]" "$@"
echo "[benchmarl] done in $((SECONDS - t0)) s"
