"""The NavHD topic names and their QoS, named once for every node, and the nodes' main loop.

Topic names are relative, so a robot namespace (`--ros-args -r __ns:=/microbot`, or the runner's
`namespace`) goes in front of them. This module imports rclpy's QoS types only, so it is cheap, but
it does need rclpy: the simulator core never imports it.
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Callable
from typing import NoReturn

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

from navhd.layout import SensorLayout, SensorSpec
from navhd.ros.params import ParameterError

DEFAULT_NAMESPACE = "/microbot"

RANGE_PREFIX = "range"  # per-sensor sensor_msgs/Range on range/<frame_id>
RANGE_ARRAY = "range_array"
SENSOR_LAYOUT = "sensor_layout"
ODOM = "odom"
TRANSITION = "transition"
ACTION = "action"
CMD_VEL = "cmd_vel"
MODEL_UPDATE = "model_update"
TELEMETRY = "telemetry"
ADAPT_REQUEST = "adapt_request"  # navhd_msgs/AdaptRequest to bridge_node (signed)
ADAPT_REPLY = "adapt_reply"  # navhd_msgs/AdaptReply from bridge_node


def range_topic(frame_id: str) -> str:
    return f"{RANGE_PREFIX}/{frame_id}"


# A late sensor frame is worthless and must never block the sensor: best effort, keep last 5.
SENSOR_QOS: QoSProfile = qos_profile_sensor_data
# Commands must arrive, and only the latest few matter.
COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE
)
# The learner must not lose experience while an update runs: reliable and deep.
TRANSITION_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE
)
# Latched: a node that starts late still gets the current layout / model.
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
# Monitoring streams (odometry, telemetry).
STATUS_QOS = COMMAND_QOS
# Signed requests to the bridge (adapt_request): deep, so that a burst of refused ones cannot push
# a genuine OFF or ROLLBACK out of the queue before the bridge has read it.
REQUEST_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE
)
# Answers to requests: kept for a reader that matched after the answer went out (it picks its
# own by sequence number).
REPLY_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def layout_to_msg(layout: SensorLayout, stamp, frame_id: str):
    """A navhd_sim SensorLayout as the navhd_msgs/SensorLayout message every node publishes."""
    from navhd_msgs.msg import SensorInfo
    from navhd_msgs.msg import SensorLayout as SensorLayoutMsg

    msg = SensorLayoutMsg(version=layout.version, sensors=[
        SensorInfo(frame_id=s.frame_id, x=s.x, y=s.y, yaw=s.yaw, field_of_view=s.fov,
                   min_range=s.min_range, max_range=s.max_range) for s in layout.sensors])
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    return msg


def layout_from_msg(msg) -> SensorLayout:
    """A navhd_msgs/SensorLayout message back as a SensorLayout (ValueError if it is invalid)."""
    return SensorLayout(tuple(
        SensorSpec(s.frame_id, s.x, s.y, s.yaw, s.field_of_view, s.min_range, s.max_range)
        for s in msg.sensors), version=msg.version)


def spin_node(make_node: Callable[[], Node], args: list[str] | None = None) -> None:
    """The `main()` of every NavHD node: init, build the node, spin, shut down cleanly.

    Ctrl-C and SIGTERM end the spin (rclpy's handlers shut the context down). Such a signal can
    land while the executor is taking a message, and rclpy then raises from inside `take_message`
    (RuntimeError) instead of ExternalShutdownException: once the context is down, that is part of
    stopping, not a failure. A bad parameter (ParameterError) is the user's to fix, not a bug: it
    is printed as its one line on stderr and the process exits with status 2 (as a bad command
    line would). Any other error while the context is still up (a missing checkpoint) propagates,
    so the process exits non-zero with the traceback. Otherwise the process ends as soon as rclpy
    is shut down (`exit_now`).
    """
    rclpy.init(args=args)
    node = None
    bad_parameter = None
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterError as exc:
        bad_parameter = exc
    except Exception:
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    if bad_parameter is not None:
        print(f"error: {bad_parameter}", file=sys.stderr)
    exit_now(0 if bad_parameter is None else 2)


def exit_now(status: int) -> NoReturn:
    """End the process with `status` at once, its output flushed, skipping interpreter teardown.

    Why: the interpreter's exit runs the C++ static destructors, and libtorch's, once torch.optim
    has run (learner_node), took 3 s on a loaded 2-core machine and at times more than 7 s (gdb:
    `TorchLibraryInit::~TorchLibraryInit`). That is past the 5 s that the runner and ros2 launch
    grant after SIGINT, so a learner that had stopped cleanly was SIGKILLed and its scenario
    reported a failure. Nothing of ours needs that teardown: the nodes close their files, links
    and sessions in destroy_node.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    ctypes.CDLL(None).fflush(None)  # C stdio too (rcutils' console log)
    os._exit(status)
