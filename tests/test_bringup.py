"""`navhd bringup` starts a scenario's nodes as processes and stops them all cleanly."""

from __future__ import annotations

import contextlib
import io
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
from navhd_bringup.runner import Runner, Running
from navhd_bringup.scenarios import NodeSpec

pytestmark = [pytest.mark.ros, pytest.mark.slow]


NAMESPACE = "/navhd_test_bringup"


def bringup_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "navhd_bringup", "bringup", *args, "--namespace", NAMESPACE]


def bringup(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        bringup_command(*args), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def test_duration_run_forwards_logs_and_stops_cleanly(untrained_checkpoint):
    proc = bringup(
        "sim_policy",
        "--duration",
        "8",
        "--set",
        f"policy_node.model={untrained_checkpoint}",
        "--set",
        "sim_node.time_scale=5",
    )
    out, _ = proc.communicate(timeout=90)
    assert proc.returncode == 0, out
    assert "[sim_node]" in out and "[policy_node]" in out
    assert "model navhd v1 (8 sensors)" in out  # the policy node's start line, forwarded
    # the duration is counted once both nodes are in the graph, so it never cuts one off mid-import
    assert "all 2 nodes up after" in out
    assert out.index("model navhd v1") < out.index("exited with")
    assert out.count("exited with") == 2


# A node that needs `delay` seconds before it joins the graph, like one importing torch cold.
LATE_NODE = """
import sys, time
time.sleep(float(sys.argv[1]))
import rclpy
rclpy.init()
node = rclpy.create_node("late_node", namespace="/navhd_test_late")
try:
    rclpy.spin(node)
except BaseException:
    pass
"""


def late_runner(*code_args: str, required: bool = True) -> Runner:
    runner = Runner("sim", namespace="/navhd_test_late", out=io.StringIO())
    proc = subprocess.Popen([sys.executable, "-c", LATE_NODE, *code_args], start_new_session=True)
    spec = NodeSpec("test", "late", "late_node", required=required)
    runner.nodes.append(Running(spec, proc, threading.Thread(target=lambda: None)))
    return runner


def test_wait_until_up_waits_for_a_late_node_to_join_the_graph():
    runner = late_runner("3")
    t0 = time.monotonic()
    try:
        assert runner.wait_until_up(threading.Event()) is None
        waited = time.monotonic() - t0
    finally:
        runner.nodes[0].pump.start()
        runner.stop()
    assert waited >= 3.0
    assert "all 1 nodes up after" in runner.out.getvalue()


def test_wait_until_up_returns_a_required_node_that_died_first():
    runner = late_runner("not-a-number")  # ValueError before rclpy: the process exits 1
    try:
        died = runner.wait_until_up(threading.Event())
    finally:
        runner.nodes[0].pump.start()
        runner.stop()
    assert died is runner.nodes[0] and died.returncode == 1


def test_wait_until_up_does_not_wait_for_an_optional_node_that_exited():
    runner = late_runner("not-a-number", required=False)
    t0 = time.monotonic()
    try:
        assert runner.wait_until_up(threading.Event()) is None
    finally:
        runner.nodes[0].pump.start()
        runner.stop()
    assert time.monotonic() - t0 < 30.0  # READY_TIMEOUT_S is 60
    assert "all 0 nodes up after" in runner.out.getvalue()


def started_pids(output: str) -> list[int]:
    """The node pids the runner logged ("started pkg/exe as name (pid N)")."""
    return [int(line.rsplit("pid ", 1)[1].rstrip(")")) for line in output.splitlines()
            if line.startswith("[bringup] started ")]


def kill_leftovers(pids: list[int]) -> list[int]:
    """SIGKILL whichever of `pids` still runs (a runner that was itself killed leaves its nodes,
    each in its own session, behind); the ones that did."""
    left = []
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(pid, signal.SIGKILL)
            left.append(pid)
    return left


def sigint_ignored() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def test_ctrl_c_stops_every_node(untrained_checkpoint):
    from rosgraph import Process, listener

    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action

    with listener(namespace=NAMESPACE) as lst:
        lst.subscribe(Action, ri.ACTION, ri.COMMAND_QOS)
        # Started with SIGINT ignored, as everything a script runs with `&` is (a background
        # `make test` and its children): Ctrl-C must still stop the scenario.
        proc = Process(bringup_command("sim_policy", "--set",
                                       f"policy_node.model={untrained_checkpoint}"),
                       name="navhd bringup", preexec_fn=sigint_ignored)
        try:
            # Up and working: both nodes' start lines, then the policy driving the sim.
            lst.wait_for(lambda: "[sim_node]" in proc.output and "model navhd v1" in proc.output,
                         90, "the sim's and the policy's start lines", [proc])
            lst.wait_for(
                lambda: sum(a.reason == Action.REASON_GREEDY for a in lst.messages(ri.ACTION))
                >= 5,
                60,
                "5 of the policy's greedy actions",
                [proc],
            )
        finally:
            code = proc.stop(timeout=60)  # SIGINT, as Ctrl-C in its terminal
            left = kill_leftovers(started_pids(proc.output))
    assert code == 0, proc.output
    assert not left, f"nodes {left} outlived the runner\n{proc.output}"
    assert proc.output.count("exited with") == 2


def test_a_dying_node_stops_the_scenario():
    # policy_node cannot start without its checkpoint: the runner must stop sim_node and fail
    proc = bringup("sim_policy", "--set", "policy_node.model=/nonexistent/model.pt")
    out, _ = proc.communicate(timeout=90)
    assert proc.returncode == 1, out
    assert "required node policy_node exited" in out
    assert "cannot read" in out  # the checkpoint error reached the log
    sim_pids = [line for line in out.splitlines() if "started navhd_sim/sim_node" in line]
    pid = int(sim_pids[0].split("pid ")[1].rstrip(")"))
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
