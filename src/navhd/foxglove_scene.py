"""A `SceneState` as Foxglove messages (the `foxglove-sdk` schemas), for the live view.

Channels of `navhd.nodes.viz_node` (the layout `bringup/foxglove/navhd.json` opens them):
  /scene     foxglove.SceneUpdate: entities "arena", "obstacles", "chaser_<k>", "robot",
             "sonars", all in the odom frame with their poses in it, each stamped with the
             time of the message it came from (odom, markers/chasers)
  /tf        foxglove.FrameTransforms: odom -> base_link -> <sensor frame_id>
  /action    JSON {action, name, scores[4], source, reason}: plot /action.scores[0..3]
  /counters  JSON `Counters.to_dict()`: episode, step, rewards, episodes_done, collisions
"""

from __future__ import annotations

import math

from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    Timestamp,
    TriangleListPrimitive,
    Vector3,
)

from navhd.scene import Disc, SceneState, cone_triangles, range_colour

ODOM_FRAME, BASE_FRAME = "odom", "base_link"
ACTION_SCHEMA = {
    "type": "object",
    "properties": {
        "action": {"type": "integer"}, "name": {"type": "string"},
        "scores": {"type": "array", "items": {"type": "number"}},
        "source": {"type": "integer"}, "reason": {"type": "integer"},
    },
}
COUNTERS_SCHEMA = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in (
        "episode", "step", "episode_reward", "total_reward", "episodes_done", "collisions")},
}
_GREY, _DARK = Color(r=0.45, g=0.45, b=0.45, a=1.0), Color(r=0.2, g=0.2, b=0.2, a=1.0)
_ROBOT = Color(r=0.12, g=0.47, b=0.71, a=1.0)
_CHASER = Color(r=0.85, g=0.1, b=0.1, a=0.9)


def stamp(ns: int) -> Timestamp:
    return Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def planar_pose(x: float, y: float, yaw: float = 0.0, z: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z),
                orientation=Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))


def _cylinders(discs: list[Disc], height: float, colour: Color) -> list[CylinderPrimitive]:
    return [CylinderPrimitive(pose=planar_pose(d.x, d.y, z=height / 2),
                              size=Vector3(x=2 * d.r, y=2 * d.r, z=height), bottom_scale=1.0,
                              top_scale=1.0, color=colour) for d in discs]


def scene_update(scene: SceneState, now_ns: int, frame: str = ODOM_FRAME) -> SceneUpdate:
    """Every entity known so far (the arena and pillars once the world markers arrived)."""
    entities = []
    if scene.arena is not None:
        w, h = scene.arena
        outline = [Point3(x=float(px), y=float(py), z=0.0)
                   for px, py in ((0, 0), (w, 0), (w, h), (0, h), (0, 0))]
        entities.append(SceneEntity(
            timestamp=stamp(now_ns), frame_id=frame, id="arena",
            lines=[LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=planar_pose(0, 0),
                                 thickness=0.02 if scene.walls else 0.005, points=outline,
                                 color=_DARK if scene.walls else _GREY)]))
        entities.append(SceneEntity(timestamp=stamp(now_ns), frame_id=frame, id="obstacles",
                                    cylinders=_cylinders(scene.obstacles, 0.15, _GREY)))
    for disc in scene.chasers:
        entities.append(SceneEntity(timestamp=stamp(scene.chasers_stamp_ns), frame_id=frame,
                                    id=disc.name, cylinders=_cylinders([disc], 0.25, _CHASER)))
    if scene.pose is not None:
        x, y, th = scene.pose
        length, width = scene.footprint
        entities.append(SceneEntity(
            timestamp=stamp(scene.pose_stamp_ns), frame_id=frame, id="robot",
            cubes=[CubePrimitive(pose=planar_pose(x, y, th, 0.025),
                                 size=Vector3(x=length, y=width, z=0.05), color=_ROBOT)]))
        if scene.layout is not None:
            entities.append(_sonars(scene, frame))
    return SceneUpdate(entities=entities)


def _sonars(scene: SceneState, frame: str) -> SceneEntity:
    assert scene.pose is not None and scene.layout is not None
    readings: list[float | None] = (list(scene.ranges) if scene.ranges is not None
                                    else [None] * len(scene.layout))
    cones = []
    for sensor, reading in zip(scene.layout.sensors, readings, strict=False):
        r, g, b, a = range_colour(sensor, reading)
        cones.append(TriangleListPrimitive(
            pose=planar_pose(0, 0, z=0.01), color=Color(r=r, g=g, b=b, a=a),
            points=[Point3(x=px, y=py, z=0.0)
                    for px, py in cone_triangles(scene.pose, sensor, reading)]))
    return SceneEntity(timestamp=stamp(scene.pose_stamp_ns), frame_id=frame, id="sonars",
                       triangles=cones)


def frame_transforms(scene: SceneState, odom: str = ODOM_FRAME,
                     base: str = BASE_FRAME) -> FrameTransforms:
    """odom -> base (from the pose) and base -> each sensor (from the layout)."""
    def planar(parent: str, child: str, x: float, y: float, yaw: float) -> FrameTransform:
        return FrameTransform(
            timestamp=stamp(scene.pose_stamp_ns), parent_frame_id=parent, child_frame_id=child,
            translation=Vector3(x=x, y=y, z=0.0),
            rotation=Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))

    out = [planar(odom, base, *scene.pose)] if scene.pose is not None else []
    out += [planar(base, s.frame_id, s.x, s.y, s.yaw)
            for s in (scene.layout.sensors if scene.layout is not None else ())]
    return FrameTransforms(transforms=out)


def action_record(scene: SceneState, source: int = 0, reason: int = 0) -> dict:
    """The /action JSON message; NaN scores (teleop, fail-safe) become null."""
    return {"action": scene.action, "name": scene.action_name,
            "scores": [s if math.isfinite(s) else None for s in scene.scores],
            "source": source, "reason": reason}
