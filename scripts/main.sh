#!/usr/bin/env bash
# Set up from nothing and run the main job; outputs go to ${OUT:-results}.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
OUT=${OUT:-results}
.venv/bin/pam-reproduce --out "$OUT/paper"
