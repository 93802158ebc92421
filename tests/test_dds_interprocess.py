"""rclpy in two separate processes: every navhd_msgs type and sensor_msgs/Range cross Fast DDS."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

HELPERS = Path(__file__).parent / "helpers"


def test_every_type_crosses_process_boundary():
    import rclpy
    from rclpy.node import Node
    from ros_samples import sample_messages, topic_for

    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
    assert int(os.environ["ROS_DOMAIN_ID"]) == int(os.environ["NAVHD_TEST_DOMAIN_ID"]) + worker
    expected = sample_messages()
    publisher = subprocess.Popen([sys.executable, str(HELPERS / "echo_publisher.py")])
    context = rclpy.Context()
    rclpy.init(context=context)
    received: dict[str, object] = {}
    try:
        node = Node("navhd_test_listener", context=context)
        for type_name, msg in expected.items():
            node.create_subscription(
                type(msg),
                topic_for(type_name),
                lambda m, t=type_name: received.setdefault(t, m),
                10,
            )
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 30.0
        while len(received) < len(expected) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
            assert publisher.poll() is None, "the publisher process died"
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        publisher.terminate()
        publisher.wait(timeout=10)
    assert set(received) == set(expected), f"never received: {set(expected) - set(received)}"
    # float32 fields come back rounded, so compare what went over the wire: the CDR bytes.
    from rclpy.serialization import serialize_message

    for type_name, msg in expected.items():
        assert serialize_message(received[type_name]) == serialize_message(msg), type_name
