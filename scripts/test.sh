#!/usr/bin/env bash
# The whole suite: lint (ruff, mypy on the core), pytest over every package, then the firmware's
# host tests through ctest.
# Runs every step even when one fails, and exits non-zero if any did.
# NAVHD_TEST_WORKERS=N runs pytest on N processes (pytest-xdist, --dist loadfile: a file's tests
# on one worker; each worker has its own ROS domain, conftest.py). The default is 0, one process:
# measured from a fresh clone on this 2-core machine (2026-12-16), 2 workers took 18 min 41 s for
# 713 tests with 5 failures, timing tests starved when both workers started node processes at
# once; the last landed CI runs passed in one process.
set -uo pipefail
cd "$(dirname "$0")/.."
status=0
bash scripts/lint.sh || status=1
workers="${NAVHD_TEST_WORKERS:-0}"
parallel=()
if [[ "$workers" != 0 ]]; then
  parallel=(-n "$workers" --dist loadfile)
fi
.venv/bin/python -m pytest -q "${parallel[@]}" "$@" || status=1
if [[ -x scripts/firmware.sh ]]; then
  bash scripts/firmware.sh host-test || status=1
fi
exit $status
