"""The robot's world as standard ROS messages: TF (tf2_msgs/TFMessage) and markers.

What robot_state_publisher and a map server would publish, so any ROS tool (Foxglove, RViz, a
bag viewer) shows the robot, its sonars and what is around it:
  /tf         odom -> base_link at every sensor frame
  /tf_static  base_link -> <sensor frame_id> for every sensor of the layout (latched)
  markers/world    visualization_msgs/MarkerArray, latched: DELETEALL, then the arena outline
                   (ns "arena"), the pillars (ns "obstacles") and the robot's footprint (ns
                   "robot", in base_link, frame-locked); republished when the world changes
  markers/chasers  MarkerArray at every sensor frame: one cylinder per chaser (ns "chasers"),
                   orange while walking, red while chasing
Builders are used by sim_node, parsers (`discs_of`, `arena_of`) by the viewers.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

from geometry_msgs.msg import Point, TransformStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import ColorRGBA
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from navhd.layout import SensorLayout
from navhd.scene import Disc

TF = "/tf"
TF_STATIC = "/tf_static"
WORLD_MARKERS = "markers/world"
CHASER_MARKERS = "markers/chasers"
# tf2_ros' own profiles: /tf reliable keep-last 100, /tf_static latched
TF_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                    reliability=ReliabilityPolicy.RELIABLE)
TF_STATIC_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)
PILLAR_HEIGHT = 0.15  # m, for the 3D view only
CHASER_HEIGHT = 0.25
ROBOT_HEIGHT = 0.05
WALKING, CHASING = (1.0, 0.5, 0.05, 0.9), (0.85, 0.1, 0.1, 0.9)


def _colour(rgba: Sequence[float]) -> ColorRGBA:
    return ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def transform(parent: str, child: str, x: float, y: float, yaw: float, stamp,
              z: float = 0.0) -> TransformStamped:
    """A planar transform: child at (x, y, z) in parent, turned by yaw about z."""
    t = TransformStamped(child_frame_id=child)
    t.header.frame_id = parent
    if stamp is not None:  # None: a message kept and stamped at each use
        t.header.stamp = stamp
    t.transform.translation.x, t.transform.translation.y = float(x), float(y)
    t.transform.translation.z = float(z)
    t.transform.rotation.z, t.transform.rotation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return t


def sensor_transforms(layout: SensorLayout, base_frame: str, stamp) -> TFMessage:
    """/tf_static: base_frame -> each sensor's frame_id, where the layout mounts it."""
    return TFMessage(transforms=[transform(base_frame, s.frame_id, s.x, s.y, s.yaw, stamp)
                                 for s in layout.sensors])


def _cylinder(ns: str, ident: int, frame: str, stamp, x: float, y: float, r: float,
              height: float, rgba: Sequence[float]) -> Marker:
    m = Marker(ns=ns, id=ident, type=Marker.CYLINDER, action=Marker.ADD)
    m.header.frame_id = frame
    if stamp is not None:
        m.header.stamp = stamp
    m.pose.position.x, m.pose.position.y, m.pose.position.z = float(x), float(y), height / 2
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = 2.0 * float(r)
    m.scale.z = height
    m.color = _colour(rgba)
    return m


def world_markers(arena: tuple[float, float], walls: bool, obstacles: Iterable[Sequence[float]],
                  footprint: tuple[float, float], odom_frame: str, base_frame: str,
                  stamp) -> MarkerArray:
    """markers/world: clear the old world, then the arena, its pillars and the robot's body."""
    clear = Marker(action=Marker.DELETEALL)
    clear.header.frame_id, clear.header.stamp = odom_frame, stamp
    outline = Marker(ns="arena", id=0, type=Marker.LINE_STRIP, action=Marker.ADD,
                     text="walls" if walls else "open")
    outline.header.frame_id, outline.header.stamp = odom_frame, stamp
    w, h = arena
    outline.points = [Point(x=float(px), y=float(py)) for px, py in
                      ((0, 0), (w, 0), (w, h), (0, h), (0, 0))]
    outline.pose.orientation.w = 1.0
    outline.scale.x = 0.02 if walls else 0.005  # line width, m
    outline.color = _colour((0.2, 0.2, 0.2, 1.0) if walls else (0.6, 0.6, 0.6, 1.0))
    pillars = [_cylinder("obstacles", k, odom_frame, stamp, x, y, r, PILLAR_HEIGHT,
                         (0.45, 0.45, 0.45, 1.0)) for k, (x, y, r) in enumerate(obstacles)]
    body = Marker(ns="robot", id=0, type=Marker.CUBE, action=Marker.ADD, frame_locked=True)
    body.header.frame_id, body.header.stamp = base_frame, stamp
    body.pose.position.z = ROBOT_HEIGHT / 2
    body.pose.orientation.w = 1.0
    body.scale.x, body.scale.y, body.scale.z = footprint[0], footprint[1], ROBOT_HEIGHT
    body.color = _colour((0.12, 0.47, 0.71, 1.0))
    return MarkerArray(markers=[clear, outline, *pillars, body])


class ChaserMarkers:
    """markers/chasers, its Marker objects kept between steps (sim_node calls it every step)."""

    def __init__(self, count: int, radius: float, odom_frame: str) -> None:
        self.msg = MarkerArray(markers=[
            _cylinder("chasers", k, odom_frame, None, 0.0, 0.0, radius, CHASER_HEIGHT, WALKING)
            for k in range(count)])
        self._walking, self._chasing = _colour(WALKING), _colour(CHASING)

    def update(self, positions: Sequence[Sequence[float]], modes: Sequence[int],
               stamp) -> MarkerArray:
        for m, (x, y), mode in zip(self.msg.markers, positions, modes, strict=True):
            m.header.stamp = stamp
            m.pose.position.x, m.pose.position.y = float(x), float(y)
            m.color = self._chasing if mode else self._walking
        return self.msg


def discs_of(msg: MarkerArray, ns: str) -> list[Disc]:
    """The cylinders of namespace `ns` (pillars, chasers) as discs, by marker id."""
    found = {m.id: Disc(f"{ns}_{m.id}", m.pose.position.x, m.pose.position.y, m.scale.x / 2)
             for m in msg.markers if m.ns == ns and m.type == Marker.CYLINDER
             and m.action == Marker.ADD}
    return [found[k] for k in sorted(found)]


def arena_of(msg: MarkerArray) -> tuple[tuple[float, float], bool] | None:
    """(width, height) and whether it has walls, from the "arena" outline; None if absent."""
    for m in msg.markers:
        if m.ns == "arena" and m.type == Marker.LINE_STRIP and m.points:
            return ((max(p.x for p in m.points), max(p.y for p in m.points)),
                    m.text != "open")
    return None


def footprint_of(msg: MarkerArray) -> tuple[float, float] | None:
    for m in msg.markers:
        if m.ns == "robot" and m.type == Marker.CUBE:
            return (m.scale.x, m.scale.y)
    return None
