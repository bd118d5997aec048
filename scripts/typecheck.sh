#!/usr/bin/env bash
# Type-check the three packages with mypy ([tool.mypy] in pyproject.toml). mypy finds a package
# by its folder's name, and two folders are installed under other names (policies/ is
# iknap_policies, benchmarks/ is iknap_bench), so it reads them through links of those names.
set -euo pipefail
cd "$(dirname "$0")/.."
root="$(pwd)"
links="$(mktemp -d)"
trap 'rm -rf "$links"' EXIT
ln -s "$root/iknap_env" "$links/iknap_env"
ln -s "$root/policies" "$links/iknap_policies"
ln -s "$root/benchmarks" "$links/iknap_bench"
PY="${PYTHON:-$root/.venv/bin/python}"
MYPYPATH="$links" "$PY" -m mypy --config-file "$root/pyproject.toml" \
    --cache-dir "$root/.pytest_cache/mypy" -p iknap_env -p iknap_policies -p iknap_bench
