"""recorder_node: record live topics to a rosbag2 bag (our `ros2 bag record`; no rosbag2 here).

Parameters:
  topics (string[])      names or fnmatch patterns, relative to the node's namespace or absolute,
                         e.g. ['range_array', 'action', 'sensor_layout', 'range/*']
  output (string)        bag folder to create (must not exist); default navhd_bag_<UTC time>
  storage (string)       'mcap' (default) or 'sqlite3'
  discovery_period (s)   how often the graph is checked for topics that appeared
  flush_interval (s)     how often what was received is put on disk (bounds a SIGKILL's loss)

Each topic's type comes from the graph (`get_topic_names_and_types`); it is subscribed with
`raw=True` and every message's CDR bytes are written as received, stamped with the node clock's
receive time. The subscription's QoS follows the publishers' (as rosbag2 does): best effort if any
publisher is, transient local if all are (so a latched SensorLayout published before the
recorder started is still recorded). SIGINT and SIGTERM close the bag cleanly.
"""
from __future__ import annotations

import datetime
import fnmatch
import importlib
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from navhd.recorder import BagRecorder, RecorderError
from navhd.ros import interface as ri
from navhd.ros.params import Param, declare

RECORD_DEPTH = 100  # a recorder must not drop messages while the disk is slow
STATUS_PERIOD = 5.0  # s between progress lines

PARAMS = (
    Param("topics", ("range_array", "action", "sensor_layout"),
          "topic names or fnmatch patterns to record", required=True),
    Param("output", "", "bag folder to create (must not exist); '' = navhd_bag_<UTC time>"),
    Param("storage", "mcap", "bag storage plugin", choices=("mcap", "sqlite3")),
    Param("discovery_period", 0.5, "s between checks of the graph for new topics", low=0.0,
          low_exclusive=True),
    Param("flush_interval", 1.0,
          "s between flushes to disk (bounds what a SIGKILL loses); 0 = on close only", low=0.0),
)


def message_class(type_name: str):
    """'pkg/msg/Name' -> the rclpy message class."""
    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def subscription_qos(publisher_qos: list[QoSProfile]) -> QoSProfile:
    """A QoS that matches every publisher, keeping what they promise (rosbag2's adaptive rule)."""
    best_effort = any(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in publisher_qos)
    latched = bool(publisher_qos) and all(
        q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in publisher_qos)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__("recorder_node")
        p = declare(self, PARAMS)
        if not p["output"]:
            stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%d_%H%M%S")
            p["output"] = f"navhd_bag_{stamp}"
        self.patterns = [self.resolve_pattern(t) for t in p["topics"]]
        if Path(p["output"]).exists():
            raise ValueError(f"output {p['output']} exists; a recorder only creates new bags")
        self.bag = BagRecorder(p["output"], p["storage"],
                               flush_interval=p["flush_interval"] or None)
        self.bag.open()
        self.refused: set[str] = set()
        self._subs = []
        self.create_timer(p["discovery_period"], self.discover)
        self.create_timer(STATUS_PERIOD, self.report)
        if p["flush_interval"] > 0:  # also when the topics go quiet, not only on the next write
            self.create_timer(p["flush_interval"], self.bag.flush)
        self.get_logger().info(
            f"recording {self.patterns} to {self.bag.path} ({p['storage']})")
        self.discover()

    def resolve_pattern(self, pattern: str) -> str:
        """Namespace-resolve a topic name that may hold fnmatch wildcards ('range/*')."""
        # rcl refuses wildcard characters, so resolve with stand-ins and put them back.
        stand_ins = {"*": "navhdwildstar", "?": "navhdwildq", "[": "navhdwildopen",
                     "]": "navhdwildclose"}
        text = pattern
        for char, token in stand_ins.items():
            text = text.replace(char, token)
        resolved = self.resolve_topic_name(text)
        for char, token in stand_ins.items():
            resolved = resolved.replace(token, char)
        return resolved

    def discover(self) -> None:
        """Subscribe to every wanted topic that has appeared since the last check."""
        for name, types in self.get_topic_names_and_types():
            if self.bag.has_topic(name) or name in self.refused:
                continue
            if not any(fnmatch.fnmatchcase(name, pat) for pat in self.patterns):
                continue
            if len(types) != 1:
                self._refuse(name, f"it carries several types {types}")
                continue
            publishers = [i.qos_profile for i in self.get_publishers_info_by_topic(name)]
            if not publishers:
                continue  # only subscribers so far: wait for a publisher to learn its QoS
            try:
                msg_class = message_class(types[0])
                self.bag.add_topic(name, types[0], qos=publishers[0])
            except (ImportError, AttributeError, ValueError, RecorderError) as err:
                self._refuse(name, str(err))
                continue
            self._subs.append(self.create_subscription(
                msg_class, name, lambda raw, n=name: self.on_message(n, raw),
                subscription_qos(publishers), raw=True))
            self.get_logger().info(f"recording {name} ({types[0]})")

    def _refuse(self, name: str, why: str) -> None:
        self.refused.add(name)
        self.get_logger().error(f"not recording {name}: {why}")

    def on_message(self, topic: str, raw: bytes) -> None:
        self.bag.write(topic, self.get_clock().now().nanoseconds, raw)

    def report(self) -> None:
        total = sum(self.bag.counts.values())
        self.get_logger().info(f"{total} messages on {len(self.bag.counts)} topics so far")

    def close(self) -> None:
        self.bag.close()
        # print, not the ROS logger: this runs after rclpy may have shut logging down.
        print(f"[recorder_node] closed {self.bag.path}: {self.bag.counts}", flush=True)

    def destroy_node(self) -> None:
        self.close()  # however the spin ended, the bag gets its metadata and MCAP summary
        super().destroy_node()


def main(args=None) -> None:
    ri.spin_node(RecorderNode, args)


if __name__ == "__main__":
    main()
