#!/usr/bin/env bash
# Set up from nothing, then the main job: the closed loop of separate node processes
# (plant_sim, adaptive_controller, reference) for 20 s on the default scenario, and the offline
# reproduction of the paper's Section V. Outputs go to ${OUT:-results}.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
OUT=${OUT:-results}
RUN="$OUT/loop-$(date +%Y%m%d-%H%M%S)"          # a new folder each run: bags are never overwritten
.venv/bin/pam-run case1_sin --duration 20 --record --report --out "$RUN"
.venv/bin/pam-reproduce --out "$OUT/paper"
echo "main: node loop with its bag and report in $RUN (bag/, report/); paper reproduction in $OUT/paper"
