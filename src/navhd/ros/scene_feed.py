"""The scene read from the robot's topics: one place for viz_node and teleop_node.

`SceneFeed` subscribes a node to odom, sensor_layout, range_array, transition, markers/world and
markers/chasers and keeps a `navhd.scene.SceneState` current; the node draws it its own way
(Foxglove channels, a terminal picture). Robot side: only topics, no simulator.
"""

from __future__ import annotations

from collections.abc import Callable

from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.time import Time
from visualization_msgs.msg import MarkerArray

from navhd.ros import interface as ri
from navhd.ros import scene as rs
from navhd.scene import SceneState, planar_yaw
from navhd_msgs.msg import RangeArray, SensorLayout, Transition


def stamp_ns(header) -> int:
    return Time.from_msg(header.stamp).nanoseconds


def _ignore(_msg) -> None:
    pass


class SceneFeed:
    """Keeps `scene` current from the topics of `node`'s namespace.

    Args:
        on_change: called after anything drawn changed (pose, ranges, world, chasers).
        on_transition: called with each Transition after the counters took it.
        on_bad_layout: called with the error of a sensor_layout that does not parse (the layout
            is then dropped: no echoes drawn; nothing else depends on it).
    """

    def __init__(self, node: Node, scene: SceneState,
                 on_change: Callable[[], None] = lambda: None,
                 on_transition: Callable[[Transition], None] = _ignore,
                 on_bad_layout: Callable[[ValueError], None] = _ignore) -> None:
        self.scene = scene
        self._changed, self._transition, self._bad_layout = (on_change, on_transition,
                                                             on_bad_layout)
        node.create_subscription(Odometry, ri.ODOM, self.on_odom, ri.STATUS_QOS)
        node.create_subscription(SensorLayout, ri.SENSOR_LAYOUT, self.on_layout, ri.LATCHED_QOS)
        node.create_subscription(RangeArray, ri.RANGE_ARRAY, self.on_ranges, ri.SENSOR_QOS)
        node.create_subscription(Transition, ri.TRANSITION, self.on_transition,
                                 ri.TRANSITION_QOS)
        node.create_subscription(MarkerArray, rs.WORLD_MARKERS, self.on_world, ri.LATCHED_QOS)
        node.create_subscription(MarkerArray, rs.CHASER_MARKERS, self.on_chasers, ri.STATUS_QOS)

    def on_odom(self, msg: Odometry) -> None:
        p = msg.pose.pose
        self.scene.pose = (p.position.x, p.position.y,
                           planar_yaw(p.orientation.z, p.orientation.w))
        self.scene.pose_stamp_ns = stamp_ns(msg.header)
        self._changed()

    def on_layout(self, msg: SensorLayout) -> None:
        try:
            self.scene.layout = ri.layout_from_msg(msg)
        except ValueError as exc:
            self.scene.layout = None
            self._bad_layout(exc)

    def on_ranges(self, msg: RangeArray) -> None:
        self.scene.ranges = list(msg.ranges)
        self._changed()

    def on_transition(self, msg: Transition) -> None:
        self.scene.counters.add(int(msg.episode), int(msg.step), float(msg.reward),
                                bool(msg.terminated), bool(msg.truncated))
        self._transition(msg)

    def on_world(self, msg: MarkerArray) -> None:
        arena = rs.arena_of(msg)
        if arena is not None:
            self.scene.arena, self.scene.walls = arena
        self.scene.obstacles = rs.discs_of(msg, "obstacles")
        self.scene.footprint = rs.footprint_of(msg) or self.scene.footprint
        self._changed()

    def on_chasers(self, msg: MarkerArray) -> None:
        self.scene.chasers = rs.discs_of(msg, "chasers")
        if msg.markers:
            self.scene.chasers_stamp_ns = stamp_ns(msg.markers[0].header)
        self._changed()
