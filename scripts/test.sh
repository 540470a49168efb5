#!/usr/bin/env bash
# Set up from nothing and run the test suite (unit, scenario, lint; DDS tests isolated).
#   bash scripts/test.sh              the whole suite: what .ci/run runs
#   bash scripts/test.sh --fast       no DDS, no install, nothing slow: the loop while working
# Further arguments go to pytest (bash scripts/test.sh --fast -k controller).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
if [ "${1:-}" = --fast ]; then
  shift
  exec .venv/bin/python -m pytest -q test -m "not dds and not install and not slow" "$@"
fi
exec .venv/bin/python -m pytest -q test "$@"
