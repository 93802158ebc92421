"""`navhd demo --viz`: the live view in Foxglove, and a bag that ROS tools show the robot from.

One demo run (sim_node + policy_node + recorder_node + viz_node, as `make demo` starts them) is
shared by the tests: a real client of the Foxglove WebSocket protocol subscribes while it runs,
and the bag it wrote is read afterwards with the `mcap` / `mcap-ros2-support` readers. The live
scene is checked against the bag: a robot entity stamped like an odom message must stand where
that odom says, a chaser entity where the sim's markers/chasers of that stamp put it.
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from foxglove_client import FoxgloveClient
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from navhd_sim.profiles import get_profile
from waiting import wait_for

REPO = Path(__file__).resolve().parents[1]
DEMO_SECONDS = 12.0
CHANNELS = {"/scene", "/action", "/counters", "/tf"}
WORLD = get_profile("nominal")  # the demo's profile
pytestmark = pytest.mark.timeout(400)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ns_of(stamp) -> int:
    """A ROS builtin_interfaces/Time or a protobuf Timestamp, in ns."""
    if hasattr(stamp, "nanosec"):
        return stamp.sec * 1_000_000_000 + stamp.nanosec
    return stamp.seconds * 1_000_000_000 + stamp.nanos


class DemoRun:
    def __init__(self, out: Path, namespace: str, port: int) -> None:
        self.out, self.namespace = out, namespace
        self.log = out.parent / "demo.log"
        cmd = [sys.executable, "-m", "navhd_bringup", "demo", "--viz", "--viz-port", str(port),
               "--duration", str(DEMO_SECONDS), "--out", str(out), "--namespace", namespace]
        self.process = subprocess.Popen(cmd, cwd=REPO, stdout=self.log.open("w"),
                                        stderr=subprocess.STDOUT)
        self.name = "navhd demo"

    def alive(self) -> bool:
        return self.process.poll() is None

    @property
    def output(self) -> str:
        return self.log.read_text(errors="replace")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("live") / "demo"
    port = free_port()
    run = DemoRun(out, f"/viz{os.getpid()}", port)
    client = FoxgloveClient(f"ws://127.0.0.1:{port}", CHANNELS).start()
    try:
        # while the demo runs: enough of the scene that robot and chasers have moved
        wait_for(lambda: len([m for m in client.messages("/scene") if _robot(m.data)]) >= 20,
                 180, "20 live scene updates with the robot", [run])
        wait_for(lambda: run.process.poll() is not None, 120, "the demo to finish")
    finally:
        client.stop()
        if run.alive():
            run.process.kill()
    assert run.process.returncode == 0, run.output
    assert client.error is None, client.error
    return run, client


def _robot(update):
    return next((e for e in update.entities if e.id == "robot"), None)


def bag_messages(run: DemoRun, topic: str) -> list:
    (mcap_file,) = (run.out / "bag").glob("*.mcap")
    return [m.ros_msg for m in read_ros2_messages(str(mcap_file), topics=[topic])]


def test_the_live_view_serves_the_scene_the_scores_and_the_counters(demo):
    run, client = demo
    assert client.server_info["name"] == "navhd"
    assert CHANNELS <= set(client.channels)
    assert client.channels["/scene"]["schemaName"] == "foxglove.SceneUpdate"
    assert f"ws://127.0.0.1:{client.url.rsplit(':', 1)[1]}" in run.output  # the URL was printed
    ids = {e.id for m in client.messages("/scene") for e in m.data.entities}
    chaser_ids = {f"chasers_{k}" for k in range(WORLD.num_chasers)}
    assert WORLD.num_chasers >= 1 and {"arena", "obstacles", "robot", "sonars"} | chaser_ids <= ids
    actions = client.messages("/action")
    assert len(actions) >= 20
    assert all(len(a.data["scores"]) == 4 and a.data["name"] for a in actions)
    assert any(all(isinstance(s, float) for s in a.data["scores"]) for a in actions)
    counters = client.messages("/counters")[-1].data
    assert counters["step"] >= 1 and counters["episode"] >= 0
    frames = {(t.parent_frame_id, t.child_frame_id) for m in client.messages("/tf")
              for t in m.data.transforms}
    assert ("odom", "base_link") in frames and len(frames) == 9  # + the eight sonars


def test_live_robot_and_chaser_poses_match_odom_and_the_sim(demo):
    run, client = demo
    odom = {ns_of(m.header.stamp): m.pose.pose for m in bag_messages(run, f"{run.namespace}/odom")}
    chasers = {ns_of(m.markers[0].header.stamp): m.markers
               for m in bag_messages(run, f"{run.namespace}/markers/chasers")}
    robot_checked = chaser_checked = 0
    positions = set()
    for update in (m.data for m in client.messages("/scene")):
        for e in update.entities:
            if e.id == "robot" and ns_of(e.timestamp) in odom:
                want, got = odom[ns_of(e.timestamp)], e.cubes[0].pose
                assert math.isclose(got.position.x, want.position.x, abs_tol=1e-9)
                assert math.isclose(got.position.y, want.position.y, abs_tol=1e-9)
                assert math.isclose(got.orientation.z, want.orientation.z, abs_tol=1e-9)
                positions.add((round(got.position.x, 4), round(got.position.y, 4)))
                robot_checked += 1
            elif e.id.startswith("chasers_") and ns_of(e.timestamp) in chasers:
                k = int(e.id.removeprefix("chasers_"))
                want = chasers[ns_of(e.timestamp)][k].pose.position
                got = e.cylinders[0].pose.position
                assert math.isclose(got.x, want.x, abs_tol=1e-9)
                assert math.isclose(got.y, want.y, abs_tol=1e-9)
                chaser_checked += 1
    assert robot_checked >= 10 and chaser_checked >= 10
    assert len(positions) >= 3  # the robot moved while we watched


def test_the_demo_bag_shows_the_robot_to_ros_tools(demo):
    run, _ = demo
    (mcap_file,) = (run.out / "bag").glob("*.mcap")
    with mcap_file.open("rb") as f:
        reader = make_reader(f)
        topics = {c.topic: reader.get_summary().schemas[c.schema_id].name
                  for c in reader.get_summary().channels.values()}
        (meta,) = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
    assert topics["/tf"] == topics["/tf_static"] == "tf2_msgs/msg/TFMessage"
    assert topics[f"{run.namespace}/markers/world"] == "visualization_msgs/msg/MarkerArray"
    assert topics[f"{run.namespace}/markers/chasers"] == "visualization_msgs/msg/MarkerArray"
    ranges = {t for t, s in topics.items() if s == "sensor_msgs/msg/Range"}
    assert len(ranges) == 8
    assert yaml.safe_load(meta.metadata["serialized_metadata"])["ros_distro"] == "jazzy"
    info = yaml.safe_load((run.out / "bag" / "metadata.yaml").read_text())
    assert info["rosbag2_bagfile_information"]["ros_distro"] == "jazzy"

    parent = {}
    for topic in ("/tf_static", "/tf"):
        for msg in bag_messages(run, topic):
            for t in msg.transforms:
                parent[t.child_frame_id] = t.header.frame_id
    sonar_frames = set()
    for topic in sorted(ranges):
        (first, *_rest) = bag_messages(run, topic)
        sonar_frames.add(first.header.frame_id)
        assert topic.endswith(first.header.frame_id) and first.radiation_type == 0  # ULTRASOUND
    assert len(sonar_frames) == 8
    for frame in sonar_frames:  # every sonar chains to odom through base_link
        chain = [frame]
        while chain[-1] in parent and len(chain) < 5:
            chain.append(parent[chain[-1]])
        assert chain == [frame, "base_link", "odom"], chain

    world = bag_messages(run, f"{run.namespace}/markers/world")
    assert world, "no markers/world in the bag"
    namespaces = {m.ns for m in world[0].markers}
    assert {"arena", "robot"} <= namespaces
    assert world[0].markers[0].action == 3  # DELETEALL: each episode's world replaces the last
    chasers = bag_messages(run, f"{run.namespace}/markers/chasers")
    assert len(chasers) >= 20 and all(len(m.markers) == WORLD.num_chasers for m in chasers)
    pillars = [m for m in world[0].markers if m.ns == "obstacles"]
    assert len(pillars) == WORLD.num_static
