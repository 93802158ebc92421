"""The viewers' scene: core geometry, Foxglove messages, ROS TF/markers, and the text view."""

from __future__ import annotations

import io
import math

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from navhd import foxglove_scene as fs
from navhd.layout import default_layout
from navhd.progress import LineProgress, progress
from navhd.ros import scene as rs
from navhd.scene import Counters, Disc, SceneState, cone_triangles, range_colour, text_view

LAYOUT = default_layout()


def decoded(message):
    """A foxglove-sdk message through its own wire form: what a Foxglove client receives."""
    schema = message.get_schema()
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    return cls.FromString(message.encode())


def scene() -> SceneState:
    return SceneState(arena=(2.0, 1.5), obstacles=[Disc("obstacles_0", 0.5, 0.5, 0.1)],
                      chasers=[Disc("chasers_0", 1.5, 1.0, 0.12)], chasers_stamp_ns=7,
                      pose=(1.0, 0.75, math.pi / 2), pose_stamp_ns=5_000_000_123,
                      layout=LAYOUT, ranges=[0.3] + [math.inf] * (len(LAYOUT) - 1), action=1,
                      scores=[0.1, 0.9, float("nan"), 0.2])


def test_the_scene_update_places_robot_and_chaser_where_the_state_says():
    update = decoded(fs.scene_update(scene(), now_ns=1))
    by_id = {e.id: e for e in update.entities}
    assert set(by_id) == {"arena", "obstacles", "chasers_0", "robot", "sonars"}
    robot = by_id["robot"]
    assert (robot.timestamp.seconds, robot.timestamp.nanos) == (5, 123)
    pose = robot.cubes[0].pose
    assert (pose.position.x, pose.position.y) == (1.0, 0.75)
    assert math.isclose(2 * math.atan2(pose.orientation.z, pose.orientation.w), math.pi / 2)
    chaser = by_id["chasers_0"].cylinders[0]
    assert (chaser.pose.position.x, chaser.size.x) == (1.5, 0.24)
    assert len(by_id["sonars"].triangles) == len(LAYOUT)


def test_frame_transforms_chain_odom_base_and_every_sonar():
    tfs = decoded(fs.frame_transforms(scene())).transforms
    parents = {t.child_frame_id: t.parent_frame_id for t in tfs}
    assert parents["base_link"] == "odom"
    assert all(parents[f] == "base_link" for f in LAYOUT.frame_ids)


def test_action_record_is_json_ready():
    record = fs.action_record(scene(), source=0, reason=0)
    assert record["name"] == "FORWARD" and record["scores"] == [0.1, 0.9, None, 0.2]


def test_cones_reach_the_echo_and_colour_by_range():
    s = LAYOUT.sensors[0]
    pts = cone_triangles((0.0, 0.0, 0.0), s, 0.4)
    far = max(math.hypot(x - s.x, y - s.y) for x, y in pts)
    assert math.isclose(far, 0.4, rel_tol=1e-9)
    near, distant = range_colour(s, 0.1), range_colour(s, s.max_range * 0.9)
    assert near[1] < distant[1] and near[3] > distant[3]  # nearer: redder and more opaque
    assert range_colour(s, math.inf)[3] < 0.3


def test_counters_follow_the_transitions():
    c = Counters()
    c.add(0, 0, 1.0, False, False)
    c.add(0, 1, -100.0, True, False)
    c.add(1, 0, 1.0, False, False)
    assert c.to_dict() == {"episode": 1, "step": 1, "episode_reward": 1.0,
                           "total_reward": -98.0, "episodes_done": 1, "collisions": 1}


def test_sim_markers_round_trip_to_the_viewers_discs():
    world = rs.world_markers((2.0, 1.5), True, [(0.5, 0.5, 0.1)], (0.1, 0.08), "odom",
                             "base_link", None)
    assert world.markers[0].action == world.markers[0].DELETEALL
    assert rs.arena_of(world) == ((2.0, 1.5), True)
    assert rs.discs_of(world, "obstacles") == [Disc("obstacles_0", 0.5, 0.5, 0.1)]
    assert rs.footprint_of(world) == (0.1, 0.08)
    chasers = rs.ChaserMarkers(2, 0.12, "odom")
    msg = chasers.update([(1.0, 1.1), (0.2, 0.3)], [0, 1], None)
    assert [(d.x, d.y, d.r) for d in rs.discs_of(msg, "chasers")] == [(1.0, 1.1, 0.12),
                                                                       (0.2, 0.3, 0.12)]
    assert msg.markers[1].color.r > msg.markers[1].color.g  # chasing: red
    tf = rs.sensor_transforms(LAYOUT, "base_link", None).transforms
    assert [t.child_frame_id for t in tf] == list(LAYOUT.frame_ids)


def test_text_view_draws_walls_robot_pillar_and_chaser():
    lines = text_view(scene(), cols=41, rows=16)
    assert len(lines) == 16 and all(len(row) == 41 for row in lines)
    assert set(lines[0]) == {"#"}
    text = "\n".join(lines)
    assert "^" in text and "o" in text and "0" in text  # robot faces +y
    with pytest.raises(ValueError):
        text_view(scene(), cols=5, rows=5)


def test_progress_is_a_plain_line_off_a_terminal():
    clock = iter([0.0, 1.0, 6.0, 7.0, 8.0]).__next__
    out = io.StringIO()
    bar = LineProgress(10, unit="ep", desc="train", stream=out, every_s=5.0, clock=clock)
    bar.update()  # t = 1: too soon
    bar.set_postfix(reward="1.0")
    bar.update()  # t = 6: a line
    bar.close()
    assert out.getvalue().splitlines() == ["train: 2/10 ep (reward=1.0)"] * 2
    assert "\r" not in out.getvalue()
    assert isinstance(progress(3, stream=io.StringIO()), LineProgress)
