#!/usr/bin/env bash
# The whole suite: lint (ruff, mypy on the core), pytest over every package, then the firmware's
# host tests through ctest.
# Runs every step even when one fails, and exits non-zero if any did.
# NAVHD_TEST_WORKERS=N runs pytest on N processes (pytest-xdist, --dist loadfile: a file's tests
# on one worker; each worker has its own ROS domain, conftest.py); 0 runs one process. The default
# is 2 where there are 2 cores or more, else 0. Measured from fresh clones on this 2-core machine
# (2026-12-16): one process 13 min of pytest, 2 workers 8 min. Two workers were tried once before
# and starved timing tests while both started node processes; those tests now wait on their
# conditions (node up, topics matched) rather than on one deadline from the start.
set -uo pipefail
cd "$(dirname "$0")/.."
status=0
bash scripts/lint.sh || status=1
cores=$(nproc 2>/dev/null || echo 1)
workers="${NAVHD_TEST_WORKERS:-$(( cores >= 2 ? 2 : 0 ))}"
parallel=()
if [[ "$workers" != 0 ]]; then
  parallel=(-n "$workers" --dist loadfile)
fi
.venv/bin/python -m pytest -q "${parallel[@]}" "$@" || status=1
if [[ -x scripts/firmware.sh ]]; then
  bash scripts/firmware.sh host-test || status=1
fi
exit $status
