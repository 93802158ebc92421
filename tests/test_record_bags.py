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
    """Frame k encodes k in its first range, so a read-back frame names its own label."""
    return [0.1 + 0.05 * k] + [math.inf] * 3 + [1.0, -math.inf, 2.0, 3.0]


def test_recorder_nodes_record_what_was_published(tmp_path):
    from rosgraph import NAMESPACE, NodeProcess, listener

    from navhd.bags import read_imitation
    from navhd.layout import default_layout
    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, RangeArray

    layout = default_layout()
    with listener() as lst:
        latched = lst.publisher(type(layout_message(layout)), ri.SENSOR_LAYOUT, ri.LATCHED_QOS)
        latched.publish(layout_message(layout))
        frames = lst.publisher(RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS)
        actions = lst.publisher(Action, ri.ACTION, ri.COMMAND_QOS)
        topics = [ri.RANGE_ARRAY, ri.ACTION, ri.SENSOR_LAYOUT]
        recorders = {
            storage: NodeProcess("navhd", "recorder_node", {
                "topics": topics, "output": str(tmp_path / storage), "storage": storage,
                "discovery_period": 0.2})
            for storage in ("mcap", "sqlite3")
        }
        procs = list(recorders.values())
        try:
            lst.wait_for(lambda: frames.get_subscription_count() == 2
                         and actions.get_subscription_count() == 2
                         and latched.get_subscription_count() == 2, 60,
                         "both recorders to subscribe", procs)
            time.sleep(0.5)  # let the reliable/latched matches settle both ways
            for k in range(N_FRAMES):
                frame = RangeArray(layout_version=layout.version, ranges=frame_ranges(k))
                frame.header.stamp = lst.node.get_clock().now().to_msg()
                frames.publish(frame)
                answer = Action(action=k % 4, source=Action.SOURCE_DEMONSTRATOR,
                                reason=Action.REASON_COMMANDED, scores=[math.nan] * 4)
                answer.header.stamp = frame.header.stamp
                actions.publish(answer)
                time.sleep(0.02)
            time.sleep(0.5)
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
        # Best effort on loopback may lose a frame under load; never a label for the wrong frame.
        assert stats["frames"] >= N_FRAMES - 2, stats
        k = np.rint((obs[:, 0] * layout.sensors[0].max_range - 0.1) / 0.05).astype(int)
        assert labels.tolist() == (k % 4).tolist()
        assert len(set(k.tolist())) == len(k)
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

    from rosgraph import NAMESPACE, NodeProcess, listener

    from navhd.bags import open_bag
    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action

    with listener() as lst:
        pub = lst.publisher(Action, ri.ACTION, ri.COMMAND_QOS)
        rec = NodeProcess("navhd", "recorder_node", {
            "topics": [ri.ACTION], "output": str(tmp_path / "b"), "storage": storage,
            "discovery_period": 0.2, "flush_interval": 0.3})
        try:
            lst.wait_for(lambda: pub.get_subscription_count() == 1, 60, "the recorder", [rec])
            time.sleep(0.5)
            for k in range(20):
                pub.publish(Action(action=k % 4, model_version=k, scores=[math.nan] * 4))
                time.sleep(0.01)
            time.sleep(1.5)  # several flush periods, no new message
            os.killpg(rec.proc.pid, signal.SIGKILL)
            rec.proc.wait(10)
        finally:
            rec.stop()
    bag = open_bag(tmp_path / "b")  # the dataset readers turn .damage into a BagWarning
    assert any("metadata.yaml" in d for d in bag.damage)
    assert len(bag.topics[f"{NAMESPACE}/{ri.ACTION}"].raws) == 20
