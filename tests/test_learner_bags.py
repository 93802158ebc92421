"""learner_node learns from rosbag2 files: DQN replay of Transitions, and imitation of
range + action recordings (MCAP and SQLite3 bags written with rosbags, as a robot's would be)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from navhd.ros_types import typestore

pytestmark = [pytest.mark.ros, pytest.mark.slow]
PLUGINS = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
LEARNER_YAML = Path(__file__).resolve().parents[1] / "bringup/config/sim_policy_learner.yaml"


def drive_demonstrator(steps: int, seed: int = 0):
    """(obs, ranges_m, action, reward, next_obs, terminated, truncated) rows from the sim."""
    from navhd_sim import MicrobotEnv

    from navhd.demonstrator import ScriptedDemonstrator

    env = MicrobotEnv()
    demo = ScriptedDemonstrator(env.layout)
    obs, info = env.reset(seed=seed)
    rows = []
    for _ in range(steps):
        ranges = info["ranges_m"]
        action = demo.act(ranges)
        nxt, reward, term, trunc, info = env.step(action)
        rows.append((obs, ranges, action, reward, nxt, term, trunc))
        obs = nxt
        if term or trunc:
            obs, info = env.reset()
            demo.reset()
    return env.layout, rows


def write(path, storage, messages):
    store = typestore("jazzy")
    with Writer(path, version=9, storage_plugin=PLUGINS[storage]) as writer:
        conns = {}
        for topic, msgtype, stamp, msg in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conns[topic], stamp, store.serialize_cdr(msg, msgtype))
    return path


def header(store, ns):
    Time = store.types["builtin_interfaces/msg/Time"]
    return store.types["std_msgs/msg/Header"](
        stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="base_link"
    )


def transition_bag(path, storage, rows):
    store = typestore("jazzy")
    T = store.types["navhd_msgs/msg/Transition"]
    msgs = [
        (
            "/microbot/transition",
            "navhd_msgs/msg/Transition",
            10**9 + i * 2 * 10**8,
            T(
                header=header(store, 10**9 + i * 2 * 10**8),
                state=obs.astype(np.float32),
                action=a,
                reward=r,
                next_state=nxt.astype(np.float32),
                terminated=te,
                truncated=tr,
                episode=0,
                step=i,
            ),
        )
        for i, (obs, _rng, a, r, nxt, te, tr) in enumerate(rows)
    ]
    return write(path, storage, msgs)


def demonstration_bag(path, storage, layout, rows):
    store = typestore("jazzy")
    ty = store.types
    info = [
        ty["navhd_msgs/msg/SensorInfo"](
            frame_id=s.frame_id,
            x=s.x,
            y=s.y,
            yaw=s.yaw,
            field_of_view=s.fov,
            min_range=s.min_range,
            max_range=s.max_range,
        )
        for s in layout.sensors
    ]
    msgs = [
        (
            "/microbot/sensor_layout",
            "navhd_msgs/msg/SensorLayout",
            10**9,
            ty["navhd_msgs/msg/SensorLayout"](
                header=header(store, 10**9), version=1, sensors=info
            ),
        )
    ]
    for i, (_obs, ranges, action, *_rest) in enumerate(rows):
        t = 2 * 10**9 + i * 2 * 10**8
        msgs.append(
            (
                "/microbot/range_array",
                "navhd_msgs/msg/RangeArray",
                t,
                ty["navhd_msgs/msg/RangeArray"](
                    header=header(store, t), layout_version=1, ranges=ranges.astype(np.float32)
                ),
            )
        )
        msgs.append(
            (
                "/microbot/action",
                "navhd_msgs/msg/Action",
                t + 10**6,
                ty["navhd_msgs/msg/Action"](
                    header=header(store, t),
                    action=action,
                    scores=np.zeros(4, np.float32),
                    model_version=0,
                    source=3,
                    reason=5,
                ),
            )
        )
    return write(path, storage, msgs)


def model_updates_from(params: dict, timeout: float):
    from rosgraph import listener, nodes

    from navhd.ros import interface as ri
    from navhd_msgs.msg import ModelUpdate

    with listener() as lst:
        lst.subscribe(ModelUpdate, ri.MODEL_UPDATE, ri.LATCHED_QOS)
        with nodes(("navhd", "learner_node", params)) as procs:
            lst.wait_for(lambda: lst.messages(ri.MODEL_UPDATE), timeout, "a ModelUpdate", procs)
            # The node logs a version after publishing it, and its log reaches our pipe later
            # than the message reaches the listener: wait for the line too before reading it.
            lst.wait_for(
                lambda: "published model v" in procs[0].output, 10, "the publish log line", procs
            )
            return lst.messages(ri.MODEL_UPDATE), procs[0].output


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_dqn_replays_transitions_from_a_bag(tmp_path, storage):
    from navhd.policy import Policy

    _layout, rows = drive_demonstrator(400)
    bag = transition_bag(tmp_path / "transitions", storage, rows)
    updates, log = model_updates_from(
        {
            "bags": [str(bag)],
            "out": str(tmp_path / "run"),
            "publish_every": 30,
            "learning_starts": 64,
        },
        timeout=60,
    )
    assert "replaying 400 transitions" in log
    # The topic is latched at depth 1 and the learner publishes every 30 updates: a listener
    # whose discovery finished late (a loaded machine) sees a later version first, so the log
    # says which was the first, and what arrived must be in order from there.
    assert "published model v1 " in log
    versions = [u.model_version for u in updates]
    assert versions[0] >= 1 and versions == sorted(set(versions)), versions
    assert Policy.from_checkpoint(updates[0].data.tobytes()).num_sensors == 8


def test_imitation_from_a_range_and_action_bag(tmp_path):
    from navhd.policy import Policy

    layout, rows = drive_demonstrator(600, seed=1)
    bag = demonstration_bag(tmp_path / "demo", "mcap", layout, rows)
    updates, log = model_updates_from(
        {"algo": "imitation", "bags": [str(bag)], "out": str(tmp_path / "run")}, timeout=240
    )
    policy = Policy.from_checkpoint(updates[0].data.tobytes())
    obs = np.array([r[0] for r in rows], np.float32)
    labels = np.array([r[2] for r in rows])
    agreement = (policy.act(obs)[0] == labels).mean()
    majority = np.bincount(labels, minlength=4).max() / len(labels)
    assert agreement > majority + 0.05, (agreement, majority)


@pytest.mark.parametrize("bags", [[], ["none"]], ids=["yaml-empty-list", "old-none-sentinel"])
def test_the_shipped_learner_yaml_starts_with_no_bags(tmp_path, untrained_checkpoint, bags):
    """`bags: []` in sim_policy_learner.yaml has no type in ROS; the learner takes it as no
    bags, and an entry "none" (how no bags used to be written) as nothing."""
    import rclpy

    from navhd.nodes.learner_node import LearnerNode

    args = ["--ros-args", "--params-file", str(LEARNER_YAML),
            "-p", f"model:={untrained_checkpoint}", "-p", f"out:={tmp_path / 'run'}"]
    if bags:
        args += ["-p", f"bags:={bags}"]
    rclpy.init(args=args)
    try:
        node = LearnerNode()
        try:
            assert node.bags == [] and node.worker.is_alive() and node.failure is None
            assert node.get_parameter("publish_every").value == 200  # the YAML's
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown()
