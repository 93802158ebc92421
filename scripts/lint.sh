#!/usr/bin/env bash
# `make lint` (and the first step of `make test`): ruff over every Python file of the workspace,
# mypy over the ROS-free core (src/navhd minus navhd.ros and navhd.nodes; pyproject.toml says
# how strict). Runs both, exits non-zero if either found something.
set -uo pipefail
cd "$(dirname "$0")/.."
status=0
.venv/bin/python -m ruff check src sim_node bringup tests bench scripts || status=1
.venv/bin/python -m mypy src/navhd || status=1
exit $status
