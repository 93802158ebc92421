"""DDS isolation for every test folder (tests/, src/test, sim_node/test, bringup/test).

DDS discovery stays on this host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: the default multicasts
out of the network interface) and each test process gets its own ROS_DOMAIN_ID, so concurrent runs
(two checkouts, CI beside a developer) and the two pytest-xdist workers of one `make test` never
hear each other. Child processes (the nodes a test starts) inherit both.
"""

from __future__ import annotations

import os
import sys

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)
if "NAVHD_TEST_DOMAIN_ID" not in os.environ:
    # Odd ids 1..99, pid-derived: unique among live runs. xdist's workers inherit the
    # controller's value and add their index, so a run holds two adjacent ids.
    os.environ["NAVHD_TEST_DOMAIN_ID"] = str(1 + 2 * (os.getpid() % 50))


def domain_of_this_worker() -> str:
    """This process's ROS_DOMAIN_ID: the run's id plus the xdist worker's index (gw0, gw1)."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or "0"
    return str(int(os.environ["NAVHD_TEST_DOMAIN_ID"]) + int(worker))


os.environ["ROS_DOMAIN_ID"] = domain_of_this_worker()

# torch's optimizers import torch._dynamo on first use, which probes for triton (the GPU kernel
# compiler that ships with the CUDA torch wheels; this project is CPU-only and never compiles).
# Loading triton's C extension inside a pytest-xdist worker that already holds the ROS, zenoh
# and pygame libraries crashed the worker once (segfault in triton/knobs.py's import, 2026-12-16
# fresh-clone run; not reproduced in a plain process). Test processes opt out of triton: with
# None in sys.modules its import raises ImportError, which torch reads as "no triton".
sys.modules.setdefault("triton", None)

# pytest-xdist (`--dist loadfile`, scripts/test.sh) hands whole files to the workers in collection
# order, so a slow file collected last runs alone while the other worker idles. These files took
# 20-100 s each in the 2026-12-16 fresh-clone runs (`--durations`); they are collected first, the
# rest in their usual order. An order only: every test still runs, alone or in any -k selection.
FIRST = (
    "tests/test_policy_security.py",
    "tests/test_closed_loop.py",
    "bringup/test/test_experiment_resume.py",
    "bringup/test/test_experiment_smoke.py",
    "tests/test_fleet_processes.py",
    "tests/test_shipped_scenarios.py",
    "tests/test_bridge_qemu.py",
    "tests/test_bag_imitation.py",
    "src/test/test_dqn.py",
    "tests/test_learner_spins.py",
)


def pytest_collection_modifyitems(session, config, items) -> None:
    root = str(config.rootpath)

    def rank(item) -> int:
        path = str(item.path).removeprefix(root).lstrip("/")
        return FIRST.index(path) if path in FIRST else len(FIRST)

    items.sort(key=rank)  # stable: within a file and among the rest, the collected order
