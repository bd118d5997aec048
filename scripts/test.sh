#!/usr/bin/env bash
# Set up everything on a fresh machine, type-check the packages and run the whole test suite;
# with no arguments, then the BenchMARL tests in their own venv (scripts/test_benchmarl.sh makes
# .venv-benchmarl: benchmarl needs a TorchRL older than the torchrl extra's). Arguments go to
# pytest, for the main suite only.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh "dev,train,ray,torchrl"
PYTHON=.venv/bin/python bash scripts/typecheck.sh  # mypy over the three packages ([tool.mypy])
export SDL_VIDEODRIVER=dummy
.venv/bin/python -m pytest -n 2 "$@"
if [ $# -eq 0 ]; then
  bash scripts/test_benchmarl.sh
fi
