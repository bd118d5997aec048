#!/usr/bin/env bash
# Set up everything on a fresh machine and run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh "dev,train,ray,torchrl"
export SDL_VIDEODRIVER=dummy
.venv/bin/python -m pytest -n 2 "$@"
