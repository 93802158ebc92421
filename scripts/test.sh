#!/usr/bin/env bash
# The whole suite: lint (ruff, mypy on the core), pytest over every package, then the firmware's
# host tests through ctest.
# Runs every step even when one fails, and exits non-zero if any did.
set -uo pipefail
cd "$(dirname "$0")/.."
status=0
bash scripts/lint.sh || status=1
.venv/bin/python -m pytest -q "$@" || status=1
if [[ -x scripts/firmware.sh ]]; then
  bash scripts/firmware.sh host-test || status=1
fi
exit $status
