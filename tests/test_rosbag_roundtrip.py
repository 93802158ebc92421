"""rosbags writes every navhd_msgs type to rosbag2 (MCAP and SQLite3); rclpy reads those bytes.

rosbags serializes its own message objects (built here by decoding rclpy's bytes), and rclpy
decodes what rosbags wrote back to messages equal to the originals (after the float32 rounding the
wire imposes): both CDR implementations agree on every field of every type. Bytes are not compared:
the two leave different padding (Fast CDR pads the end of a message to 4 bytes, and its alignment
padding is not zeroed).
"""

from __future__ import annotations

import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer

from navhd.ros_types import message_definitions, typestore

pytestmark = pytest.mark.ros


@pytest.mark.parametrize(
    "plugin", [StoragePlugin.MCAP, StoragePlugin.SQLITE3], ids=["mcap", "sqlite3"]
)
def test_every_type_through_a_bag(tmp_path, plugin):
    from rclpy.serialization import deserialize_message, serialize_message
    from ros_samples import message_class, sample_messages, topic_for

    store = typestore("jazzy")
    samples = sample_messages()
    assert set(message_definitions()) <= set(samples), "a navhd_msgs type has no sample"
    rclpy_bytes = {t: bytes(serialize_message(m)) for t, m in samples.items()}
    # What rclpy itself gets back from its own bytes: the originals rounded to float32.
    as_sent = {t: deserialize_message(b, message_class(t)) for t, b in rclpy_bytes.items()}

    bag = tmp_path / "bag"
    with Writer(bag, version=9, storage_plugin=plugin) as writer:
        for i, (type_name, raw) in enumerate(rclpy_bytes.items()):
            conn = writer.add_connection(topic_for(type_name), type_name, typestore=store)
            ours = store.deserialize_cdr(raw, type_name)
            writer.write(conn, 1_000_000_000 + i, store.serialize_cdr(ours, type_name))

    seen = {}
    with Reader(bag) as reader:
        assert reader.message_count == len(samples)
        for conn, _stamp, raw in reader.messages():
            msg = deserialize_message(raw, message_class(conn.msgtype))
            seen[conn.msgtype] = msg
            assert msg == as_sent[conn.msgtype], conn.msgtype
    assert set(seen) == set(samples)
    assert seen["navhd_msgs/msg/RangeArray"].ranges[1] == float("inf")
    assert (
        seen["navhd_msgs/msg/ModelUpdate"].data.tobytes()
        == samples["navhd_msgs/msg/ModelUpdate"].data.tobytes()
    )


def test_mcap_library_decodes_our_mcap(tmp_path):
    """A third reader (the mcap package, as Foxglove uses) decodes what rosbags wrote."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.serialization import serialize_message
    from ros_samples import sample_messages, topic_for

    store = typestore("jazzy")
    samples = sample_messages()
    bag = tmp_path / "bag"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for i, (type_name, msg) in enumerate(samples.items()):
            conn = writer.add_connection(topic_for(type_name), type_name, typestore=store)
            writer.write(conn, 1_000 + i, bytes(serialize_message(msg)))
    (mcap_file,) = bag.glob("*.mcap")
    with open(mcap_file, "rb") as f:
        decoded = {
            channel.topic: msg
            for _s, channel, _m, msg in make_reader(
                f, decoder_factories=[DecoderFactory()]
            ).iter_decoded_messages()
        }
    action = decoded[topic_for("navhd_msgs/msg/Action")]
    assert action.action == 3 and action.model_version == 42
    telemetry = decoded[topic_for("navhd_msgs/msg/Telemetry")]
    assert telemetry.inference_instructions == 5800
    assert (telemetry.host_action_timeouts, telemetry.malformed_actions,
            telemetry.stop_reason) == (1, 2, 3)  # the last fields too (REASON_MALFORMED)
    assert len(decoded) == len(samples)
