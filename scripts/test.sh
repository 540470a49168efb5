#!/usr/bin/env bash
# Set up from nothing and run the test suite (unit, scenario, lint; DDS tests isolated).
#   bash scripts/test.sh              the whole suite: what .ci/run runs
#   bash scripts/test.sh --fast       no DDS, no install, nothing slow: the loop while working
# Further arguments go to pytest (bash scripts/test.sh --fast -k controller).
# The tests run in parallel (pytest-xdist): one worker a core, 4 at most (PAM_TEST_WORKERS=N
# sets it; 1 runs them in this process). On this 2-core machine: 17 min with 2 workers
# (2026-12-22), 12.5-15.6 since the collector's stop is short, 11.2-11.9 (674-712 s of pytest, clean
# clone) since two DDS tests stopped waiting for nothing (2026-12-25); 27 with 1; 11 with 3, but
# then the tests that time the wall clock (replay's timing, pam-check-driver, the driver's
# reply timeouts) failed, 3 of 502 a run in 3 runs (2026-12-22). Each DDS
# test talks on a ROS_DOMAIN_ID of its own, locked against every other worker and run on the
# machine (test/helpers/dds.py).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cores=$(nproc 2>/dev/null || echo 2)
workers=${PAM_TEST_WORKERS:-$(( cores < 4 ? cores : 4 ))}
par=()
if [ "$workers" -gt 1 ]; then
  par=(-n "$workers" --dist loadgroup)
fi
if [ "${1:-}" = --fast ]; then
  shift
  exec .venv/bin/python -m pytest -q "${par[@]}" test -m "not dds and not install and not slow" "$@"
fi
exec .venv/bin/python -m pytest -q "${par[@]}" test "$@"
