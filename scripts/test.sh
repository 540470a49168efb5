#!/usr/bin/env bash
# Set up from nothing and run the whole test suite (unit, scenario, lint; DDS tests isolated).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/python -m pytest -q test "$@"
