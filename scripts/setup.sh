#!/usr/bin/env bash
# Create (or reuse) the venv .venv with ROS 2 Jazzy from PyPI wheels and pam_control installed
# (editable, with its test tools). Every package is pinned by constraints.txt, so a fresh machine
# installs what CI tested. Needs only python3 (>= 3.10) with venv and pip. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
PIP=(.venv/bin/python -m pip install -q -c constraints.txt)
"${PIP[@]}" --upgrade pip
"${PIP[@]}" -r requirements-ros.txt
"${PIP[@]}" -e '.[test,fast]'
echo "setup: .venv ready ($(.venv/bin/python --version))"
