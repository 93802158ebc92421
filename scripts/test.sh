#!/usr/bin/env bash
# The whole suite: lint (ruff, mypy on the core), pytest over every package, then the firmware's
# host tests through ctest.
# Runs every step even when one fails, and exits non-zero if any did.
# pytest runs on NAVHD_TEST_WORKERS processes (pytest-xdist; default 2, the cores: most tests wait
# on child processes, so two at a time keep both cores busy; 0 runs in this one process).
# Each test file runs whole on one worker (--dist loadfile): its module fixtures are built once
# and tests of one file that share a build folder or a port never run at once. Each worker has its
# own ROS domain (conftest.py).
set -uo pipefail
cd "$(dirname "$0")/.."
status=0
bash scripts/lint.sh || status=1
workers="${NAVHD_TEST_WORKERS:-2}"
parallel=()
if [[ "$workers" != 0 ]]; then
  parallel=(-n "$workers" --dist loadfile)
fi
.venv/bin/python -m pytest -q "${parallel[@]}" "$@" || status=1
if [[ -x scripts/firmware.sh ]]; then
  bash scripts/firmware.sh host-test || status=1
fi
exit $status
