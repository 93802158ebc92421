"""recorder_node over real DDS: this test process publishes, two recorder processes record.

The test publishes a latched SensorLayout (before the recorders exist), then RangeArray frames at
50 Hz, each answered by an Action that copies its stamp, as policy_node does. One recorder writes
MCAP and stops on SIGINT, the other SQLite3 and stops on SIGTERM; `read_imitation` must give back
every frame with its own label, and the mcap package must decode the MCAP bag.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

N_FRAMES = 40


def layout_message(layout):
    from navhd_msgs.msg import SensorInfo, SensorLayout

    return SensorLayout(version=layout.version, sensors=[
        SensorInfo(frame_id=s.frame_id, x=s.x, y=s.y, yaw=s.yaw, field_of_view=s.fov,
                   min_range=s.min_range, max_range=s.max_range) for s in layout.sensors])


def frame_ranges(k: int) -> list[float]:
    """Frame k encodes k in its first range, so a read-back frame names its own label (a valid
    reading, inside the sonar's [0.15, 6.45] m, for k < 300)."""
    return [0.2 + 0.02 * k] + [math.inf] * 3 + [1.0, -math.inf, 2.0, 3.0]


def frame_index(first_range: np.ndarray) -> np.ndarray:
    return np.rint((first_range - 0.2) / 0.02).astype(int)


def test_recorder_nodes_record_what_was_published(tmp_path):
    from recorded import recorded
    from rosgraph import NAMESPACE, NodeProcess, listener
    from waiting import resend_until, wait_for

    from navhd.bags import read_imitation
    from navhd.layout import default_layout
    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, RangeArray

    layout = default_layout()
    bags = {storage: tmp_path / storage for storage in ("mcap", "sqlite3")}
    on_disk = {f"{NAMESPACE}/{ri.RANGE_ARRAY}": RangeArray, f"{NAMESPACE}/{ri.ACTION}": Action}
    frame_topic, action_topic = on_disk
    with listener() as lst:
        latched = lst.publisher(type(layout_message(layout)), ri.SENSOR_LAYOUT, ri.LATCHED_QOS)
        latched.publish(layout_message(layout))
        frames = lst.publisher(RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS)
        actions = lst.publisher(Action, ri.ACTION, ri.COMMAND_QOS)
        topics = [ri.RANGE_ARRAY, ri.ACTION, ri.SENSOR_LAYOUT]
        recorders = {
            storage: NodeProcess("navhd", "recorder_node", {
                "topics": topics, "output": str(path), "storage": storage,
                "discovery_period": 0.2, "flush_interval": 0.2})
            for storage, path in bags.items()
        }
        procs = list(recorders.values())
        sent = 0

        def publish_frame() -> None:
            """Frame `sent` and the Action that answers it (same stamp, label sent % 4)."""
            nonlocal sent
            frame = RangeArray(layout_version=layout.version, ranges=frame_ranges(sent))
            frame.header.stamp = lst.node.get_clock().now().to_msg()
            frames.publish(frame)
            answer = Action(action=sent % 4, source=Action.SOURCE_DEMONSTRATOR,
                            reason=Action.REASON_COMMANDED, scores=[math.nan] * 4,
                            model_version=sent)
            answer.header.stamp = frame.header.stamp
            actions.publish(answer)
            sent += 1

        def both_hold(condition) -> bool:
            return all(condition(recorded(path, on_disk)) for path in bags.values())

        try:
            lst.wait_for(lambda: frames.get_subscription_count() == 2
                         and actions.get_subscription_count() == 2
                         and latched.get_subscription_count() == 2, 60,
                         "both recorders to subscribe", procs)
            # Warm-up frames until each recorder has a frame and an action on disk: then every
            # match is up on both sides (a writer can see a reader before the reader sees it).
            resend_until(publish_frame,
                         lambda: both_hold(lambda held: held[frame_topic] and held[action_topic]),
                         30, "a frame and an action on disk in both bags", procs,
                         period=0.2, poll=0.2)
            first = sent
            for _ in range(N_FRAMES):
                publish_frame()
                time.sleep(0.02)  # the publishing rate (50 Hz), not a wait for anything
            last = sent - 1

            def run_on_disk(held) -> bool:
                run = [f for f in held[frame_topic] if frame_index(f.ranges[0]) >= first]
                return (any(a.model_version == last for a in held[action_topic])
                        and len(run) >= N_FRAMES - 2)

            # Best effort on loopback may lose a frame under load; the last action is reliable.
            wait_for(lambda: both_hold(run_on_disk), 15,
                     "the run's last action and frames on disk in both bags", procs, poll=0.2)
        finally:
            recorders["mcap"].stop()  # SIGINT
            sq = recorders["sqlite3"]
            if sq.alive():
                import os
                import signal

                os.killpg(sq.proc.pid, signal.SIGTERM)
                sq.proc.wait(15)
            for p in procs:
                p.stop()
    for storage, proc in recorders.items():
        assert proc.proc.returncode == 0, proc.output
        assert "closed" in proc.output, proc.output
        assert (tmp_path / storage / "metadata.yaml").is_file()
        obs, labels, stats = read_imitation(tmp_path / storage)
        assert stats["clock"] == "header" and stats["range_source"] == "array"
        assert stats["action_topic"] == f"{NAMESPACE}/{ri.ACTION}"
        # Never a label for the wrong frame; at most 2 of the run lost (best effort).
        k = frame_index(obs[:, 0] * layout.sensors[0].max_range)
        assert labels.tolist() == (k % 4).tolist()
        assert len(set(k.tolist())) == len(k)
        assert (k >= first).sum() >= N_FRAMES - 2, stats
        assert obs[0, 1] == 1.0 and obs[0, 5] == 0.0  # REP 117 +Inf / -Inf survived the trip

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (mcap_file,) = (tmp_path / "mcap").glob("*.mcap")
    with mcap_file.open("rb") as f:
        seen = {}
        for _s, channel, _m, msg in make_reader(
                f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            seen.setdefault(channel.topic, []).append(msg)
    assert len(seen[f"{NAMESPACE}/{ri.SENSOR_LAYOUT}"]) == 1
    assert seen[f"{NAMESPACE}/{ri.SENSOR_LAYOUT}"][0].sensors[0].frame_id == "sonar_front"
    assert {a.action for a in seen[f"{NAMESPACE}/{ri.ACTION}"]} == {0, 1, 2, 3}


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_killed_recorder_node_keeps_what_it_flushed(tmp_path, storage):
    """SIGKILL gives no chance to close: the periodic flush is what keeps the data."""
    import os
    import signal

    from recorded import recorded
    from rosgraph import NAMESPACE, NodeProcess, listener
    from waiting import resend_until, wait_for

    from navhd.bags import open_bag
    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action

    topic = f"{NAMESPACE}/{ri.ACTION}"
    bag = tmp_path / "b"
    warm_up = 1000  # model_version of the warm-up actions; the run's are 0..19

    def on_disk() -> list:
        return recorded(bag, {topic: Action})[topic]

    with listener() as lst:
        pub = lst.publisher(Action, ri.ACTION, ri.COMMAND_QOS)
        rec = NodeProcess("navhd", "recorder_node", {
            "topics": [ri.ACTION], "output": str(bag), "storage": storage,
            "discovery_period": 0.2, "flush_interval": 0.3})
        try:
            lst.wait_for(lambda: pub.get_subscription_count() == 1, 60, "the recorder", [rec])
            # Until one is on disk: the recorder hears this publisher (both sides matched).
            resend_until(lambda: pub.publish(Action(model_version=warm_up, scores=[math.nan] * 4)),
                         on_disk, 30, "a warm-up action on disk", [rec], period=0.2, poll=0.2)
            for k in range(20):
                pub.publish(Action(action=k % 4, model_version=k, scores=[math.nan] * 4))
                time.sleep(0.01)  # a publishing rate (the writer keeps 10), not a wait
            # No new message after these: only the periodic flush can put the last on disk.
            wait_for(lambda: [a for a in on_disk() if a.model_version == 19], 10,
                     "the last action flushed to disk", [rec], poll=0.1)
            os.killpg(rec.proc.pid, signal.SIGKILL)
            rec.proc.wait(10)
        finally:
            rec.stop()
    bag_read = open_bag(bag)  # the dataset readers turn .damage into a BagWarning
    assert any("metadata.yaml" in d for d in bag_read.damage)
    from rclpy.serialization import deserialize_message

    versions = [deserialize_message(raw, Action).model_version
                for raw in bag_read.topics[topic].raws]
    assert [v for v in versions if v != warm_up] == list(range(20))
