#!/usr/bin/env bash
# Set up everything on a fresh machine and run the main job: the quick benchmark (all studies).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh "dev"
out=${1:-results/quick}
.venv/bin/python -m iknap_bench.run --study all --preset quick --out "$out"
echo "report: $out/report.md"
