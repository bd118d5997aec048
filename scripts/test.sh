#!/usr/bin/env bash
# Set up everything on a fresh machine, type-check the packages and run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh "dev,train,ray,torchrl"
PYTHON=.venv/bin/python bash scripts/typecheck.sh  # mypy over the three packages ([tool.mypy])
export SDL_VIDEODRIVER=dummy
.venv/bin/python -m pytest -n 2 "$@"
