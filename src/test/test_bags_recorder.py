"""navhd.recorder.BagRecorder: bags that rosbags, the mcap package and navhd.bags read back."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest
import yaml
from rosbags.rosbag2 import Reader

from navhd.recorder import BagRecorder, RecorderError, qos_for_bag
from navhd.ros_types import typestore

TYPE = "navhd_msgs/msg/Action"


def action_bytes(k: int) -> bytes:
    import numpy as np

    store = typestore("jazzy")
    msg = store.types[TYPE](
        header=store.types["std_msgs/msg/Header"](
            stamp=store.types["builtin_interfaces/msg/Time"](sec=k, nanosec=0), frame_id=""),
        action=k % 4, scores=np.zeros(4, np.float32), model_version=k, source=2, reason=5)
    return bytes(store.serialize_cdr(msg, TYPE))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_written_bag_reads_back_in_rosbags(tmp_path, storage):
    with BagRecorder(tmp_path / "b", storage) as bag:
        bag.add_topic("/a", TYPE)
        for k in range(5):
            bag.write("/a", 10**9 + k, action_bytes(k))
    assert bag.closed and bag.counts == {"/a": 5}
    store = typestore("jazzy")
    with Reader(tmp_path / "b") as reader:
        got = [store.deserialize_cdr(raw, c.msgtype).model_version
               for c, _t, raw in reader.messages()]
    assert got == [0, 1, 2, 3, 4]


def test_every_message_is_checksummed(tmp_path):
    import sqlite3
    import zlib

    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    from navhd.bags.storage import SQLITE_CRC_TABLE

    for storage in ("mcap", "sqlite3"):
        with BagRecorder(tmp_path / storage, storage, flush_interval=None) as bag:
            bag.add_topic("/a", TYPE)
            for k in range(5):
                bag.write("/a", 10**9 + k, action_bytes(k))
                bag.flush()
    with (tmp_path / "mcap" / "mcap.mcap").open("rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(chunks) == 5 and all(c.uncompressed_crc == zlib.crc32(c.data) for c in chunks)
    with sqlite3.connect(tmp_path / "sqlite3" / "sqlite3.db3") as conn:
        rows = conn.execute(f"SELECT data, crc32 FROM messages JOIN {SQLITE_CRC_TABLE} "
                            "ON message_id = messages.id").fetchall()
    assert len(rows) == 5 and all(zlib.crc32(data) == crc for data, crc in rows)


def test_misuse_is_refused(tmp_path):
    with pytest.raises(ValueError, match="storage"):
        BagRecorder(tmp_path / "x", "rosbag1")
    with BagRecorder(tmp_path / "b") as bag:
        with pytest.raises(RecorderError, match="before add_topic"):
            bag.write("/a", 1, b"")
        with pytest.raises(RecorderError, match="no message definition"):
            bag.add_topic("/a", "nope_msgs/msg/Nothing")
        bag.add_topic("/a", TYPE)
        with pytest.raises(RecorderError, match="already added"):
            bag.add_topic("/a", TYPE)
    with pytest.raises(RecorderError, match="not open"):
        bag.write("/a", 1, action_bytes(0))
    bag.close()  # twice is fine


def test_qos_goes_into_the_metadata(tmp_path):
    from rclpy.qos import qos_profile_sensor_data

    with BagRecorder(tmp_path / "b", "sqlite3") as bag:
        bag.add_topic("/a", TYPE, qos=qos_profile_sensor_data)
        bag.write("/a", 1, action_bytes(0))
    meta = yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())
    (topic,) = meta["rosbag2_bagfile_information"]["topics_with_message_count"]
    (qos,) = topic["topic_metadata"]["offered_qos_profiles"]
    assert qos["reliability"] == "best_effort" and qos["depth"] == 5
    assert qos_for_bag(None) == []


_INTERRUPTED = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, sys.argv[2])
    from test_bags_recorder import TYPE, action_bytes
    from navhd.recorder import BagRecorder
    raw = action_bytes(1)
    with BagRecorder(sys.argv[1], "mcap") as bag:
        bag.add_topic("/a", TYPE)
        k = 0
        while True:
            bag.write("/a", k, raw)
            k += 1
            if k == 20:
                print("wrote 20", flush=True)
            time.sleep(0.001)
""")


def _as_in_a_terminal() -> None:
    """Ctrl-C's default action, as a terminal's foreground job has it: a pytest started with
    `&` from a script has SIGINT ignored, and its children would inherit that."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_closes_the_bag(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", _INTERRUPTED, str(tmp_path / "b"),
                             os.path.dirname(__file__)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, preexec_fn=_as_in_a_terminal)
    try:
        assert proc.stdout.readline().strip() == b"wrote 20"  # mid-recording
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert b"KeyboardInterrupt" in err  # it did stop on Ctrl-C...
    meta = yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())  # ...and closed
    count = meta["rosbag2_bagfile_information"]["message_count"]
    with Reader(tmp_path / "b") as reader:  # rosbags needs the MCAP footer and summary
        assert reader.message_count == count > 10
