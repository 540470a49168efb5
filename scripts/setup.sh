#!/usr/bin/env bash
# Create (or reuse) the venv .venv with ROS 2 Jazzy from PyPI wheels and pam_control installed.
# Needs only python3 (>= 3.10) with venv and pip. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -r requirements-ros.txt
.venv/bin/python -m pip install -q -e '.[test]'
echo "setup: .venv ready ($(.venv/bin/python --version))"
