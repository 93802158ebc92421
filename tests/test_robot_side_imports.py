"""The robot-side nodes load neither the simulator nor its libraries, measured in the real process.

policy_node and bridge_node run on the robot's host, where the simulator has no business: each is
started as `ros2 run` would start it, with PYTHONPROFILEIMPORTTIME=1 (`python -X importtime`), so
the interpreter itself reports every module the process imports over its whole life, lazy imports
included. The node is made to do its job first (the policy answers a frame; the bridge opens its
serial port, waits for the firmware's Hello and gives up on a silent line), then stopped.
"""

from __future__ import annotations

import os
import re

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

FORBIDDEN = ("navhd_sim", "gymnasium", "pymunk")
IMPORT_LINE = re.compile(r"import time:\s+\d+ \|\s+\d+ \|\s*(\S+)")


def imported_modules(output: str) -> set[str]:
    return {m.group(1) for m in IMPORT_LINE.finditer(output)}


def assert_simulator_free(proc) -> None:
    modules = imported_modules(proc.output)
    assert {"rclpy", "navhd.layout"} <= modules, "the import report is missing"
    loaded = sorted(m for m in modules if m.split(".")[0] in FORBIDDEN)
    assert not loaded, f"{proc.name} imported {loaded}"


def test_import_report_is_parsed():
    line = "import time:       338 |        338 |   navhd_sim.world"
    assert imported_modules(line) == {"navhd_sim.world"}


def test_policy_node_answers_without_loading_the_simulator(untrained_checkpoint, monkeypatch):
    from rosgraph import listener, nodes
    from test_policy_node import wait_until_answering

    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, RangeArray

    monkeypatch.setenv("PYTHONPROFILEIMPORTTIME", "1")
    params = {"model": str(untrained_checkpoint), "timeout": 0.5}
    with nodes(("navhd", "policy_node", params)) as procs, listener() as lst:
        lst.subscribe(Action, ri.ACTION, ri.COMMAND_QOS)
        lst.frames = lst.publisher(RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS)
        wait_until_answering(lst, procs, 60)
        assert procs[0].stop() == 0, procs[0].output[-3000:]
    assert_simulator_free(procs[0])


def test_bridge_node_runs_its_link_without_loading_the_simulator(monkeypatch):
    from qemu_board import free_port
    from rosgraph import listener, nodes

    monkeypatch.setenv("PYTHONPROFILEIMPORTTIME", "1")
    controller, device = os.openpty()  # a serial cable with a silent robot on it
    try:
        params = {
            "port": os.ttyname(device),
            "handshake_timeout": 0.5,
            "reconnect_max": 0.5,
            "zenoh_mode": "peer",
            "zenoh_listen": [f"tcp/127.0.0.1:{free_port()}"],
            "zenoh_multicast_scouting": False,
        }
        with nodes(("navhd", "bridge_node", params)) as procs, listener() as lst:
            lst.wait_for(lambda: "reconnecting" in procs[0].output, 60,
                         "the bridge giving up on the silent line", procs)
            assert procs[0].stop() == 0, procs[0].output[-3000:]
    finally:
        os.close(controller)
        os.close(device)
    assert_simulator_free(procs[0])
