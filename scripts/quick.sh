#!/usr/bin/env bash
# Set up everything on a fresh machine and run the main job: the quick benchmark (all studies).
#
#   bash scripts/quick.sh [OUT] [--no-setup] [--resume | --overwrite] [iknap-bench options]
#
# OUT (default results/quick) is the results folder. Run again on a folder that holds an
# earlier run, it resumes that run (the episodes already in OUT/episodes.csv are kept, the
# rest run, the report is rewritten); --overwrite starts over instead. --no-setup skips
# scripts/setup.sh (the venv is already installed). Every other option goes to iknap-bench
# after the script's own (--study all --preset quick --out OUT), so it can replace them.
set -euo pipefail
cd "$(dirname "$0")/.."
out=results/quick
if [ $# -gt 0 ] && [[ "$1" != -* ]]; then
  out=$1
  shift
fi
setup=1
mode=""
pass=()
for arg in "$@"; do
  case "$arg" in
    --no-setup) setup=0 ;;
    --resume | --overwrite)
      if [ -n "$mode" ] && [ "$mode" != "$arg" ]; then
        echo "quick.sh: --resume and --overwrite exclude each other" >&2
        exit 2
      fi
      mode=$arg ;;
    *) pass+=("$arg") ;;
  esac
done
if [ "$setup" = 1 ]; then
  bash scripts/setup.sh "dev"
fi
if [ -z "$mode" ]; then
  if [ -s "$out/episodes.csv" ]; then
    mode=--resume
  else
    mode=--overwrite  # nothing to keep: a fresh run
  fi
fi
if [ "$mode" = --resume ] && [ -s "$out/episodes.csv" ]; then
  echo "quick.sh: $out holds an earlier run: resuming it (its episodes are kept, the rest run," \
       "the report is rewritten); pass --overwrite to start over"
elif [ "$mode" = --overwrite ] && [ -s "$out/episodes.csv" ]; then
  echo "quick.sh: $out holds an earlier run: overwriting it (--overwrite)"
else
  echo "quick.sh: writing a new run to $out"
fi
.venv/bin/python -m iknap_bench.run --study all --preset quick --out "$out" "$mode" \
  ${pass[@]+"${pass[@]}"}
echo "report: $out/report.md"
