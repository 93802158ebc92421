"""Bags that admit damage: checksums on disk, the policy's frame rules in training, bad schemas.

Three attacks on the dataset path, each shown working where it worked before (a bag without
checksums, the old clip-and-keep mapping, a traceback) and then refused:
- 20 flipped bytes turn a 2.0 m reading into 0.5 m: a valid reading, which no range check can
  catch; only a checksum can. The recorder's MCAP chunks and SQLite3 rows carry CRC-32s now.
- finite readings outside [min_range, max_range] (10 m, 1e30, FLT_MAX): the dataset reader runs
  the policy's own FrameGuard, so training sees what acting sees and drops what acting refuses.
- a RangeArray definition without a field: a BagError naming the bag, the topic and the field.
"""
from __future__ import annotations

import math
import struct
import subprocess
import sys
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from navhd.bags import BagError, BagWarning, read_imitation
from navhd.failsafe import FrameGuard, Reason
from navhd.layout import default_layout, normalize
from navhd.recorder import BagRecorder
from navhd.ros_types import typestore

MS = 1_000_000
T0 = 1_000 * MS
STORE = typestore("jazzy")
LAYOUT = default_layout()
MAXR = LAYOUT.as_arrays()["max_range"]
D = len(LAYOUT)
RANGES, ACTIONS, LAYOUTS = "/microbot/range_array", "/microbot/action", "/microbot/sensor_layout"
TYPES = {RANGES: "navhd_msgs/msg/RangeArray", ACTIONS: "navhd_msgs/msg/Action",
         LAYOUTS: "navhd_msgs/msg/SensorLayout"}
FLT_MAX = float(np.finfo(np.float32).max)


# ------------------------------------------------------------------ recording


def header(ns: int):
    time = STORE.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    return STORE.types["std_msgs/msg/Header"](stamp=time, frame_id="base_link")


def layout_cdr() -> bytes:
    info = STORE.types["navhd_msgs/msg/SensorInfo"]
    msg = STORE.types[TYPES[LAYOUTS]](header=header(T0), version=LAYOUT.version, sensors=[
        info(frame_id=s.frame_id, x=s.x, y=s.y, yaw=s.yaw, field_of_view=s.fov,
             min_range=s.min_range, max_range=s.max_range) for s in LAYOUT.sensors])
    return bytes(STORE.serialize_cdr(msg, TYPES[LAYOUTS]))


def frame_cdr(k: int, ranges) -> bytes:
    msg = STORE.types[TYPES[RANGES]](header=header(T0 + k * 20 * MS), layout_version=1,
                                     ranges=np.asarray(ranges, np.float32))
    return bytes(STORE.serialize_cdr(msg, TYPES[RANGES]))


def action_cdr(k: int) -> bytes:
    msg = STORE.types[TYPES[ACTIONS]](header=header(T0 + k * 20 * MS), action=k % 4,
                                      scores=np.full(4, np.nan, np.float32), model_version=0,
                                      source=3, reason=5)
    return bytes(STORE.serialize_cdr(msg, TYPES[ACTIONS]))


def messages(frames):
    """(topic, receive ns, CDR) in recording order: the layout, then each frame and its answer
    (an Action stamped like the frame, as demonstrator_node does)."""
    out = [(LAYOUTS, T0 - MS, layout_cdr())]
    for k, ranges in enumerate(frames):
        t = T0 + k * 20 * MS
        out += [(RANGES, t + MS, frame_cdr(k, ranges)), (ACTIONS, t + 2 * MS, action_cdr(k))]
    return out


def record(path: Path, frames, storage="mcap", flush_every: int | None = None) -> Path:
    """A bag as navhd.recorder writes it; `flush_every` frames closes an MCAP chunk."""
    with BagRecorder(path, storage, flush_interval=None) as bag:
        for topic, msgtype in TYPES.items():
            bag.add_topic(topic, msgtype)
        for topic, ns, raw in messages(frames):
            bag.write(topic, ns, raw)
            if flush_every and topic == ACTIONS and (ns - T0) // (20 * MS) % flush_every == \
                    flush_every - 1:
                bag.flush()
    return path


def record_without_checksums(path: Path, frames, storage="mcap") -> Path:
    """The same bag as rosbags' own writer makes it: what navhd.recorder wrote before."""
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {t: writer.add_connection(t, ty, typestore=STORE) for t, ty in TYPES.items()}
        for topic, ns, raw in messages(frames):
            writer.write(conns[topic], ns, raw)
    return path


def storage_file(bag: Path) -> Path:
    (file,) = [p for p in bag.iterdir() if p.suffix in (".mcap", ".db3")]
    return file


# ------------------------------------------------------------------ 20 flipped bytes


TWO_M = np.float32(2.0)
HALF_M = np.float32(0.5)


def steady_frames(n: int = 60) -> list[np.ndarray]:
    """Sensor 0 reads 2.0 m in every frame; the others differ per frame."""
    return [np.array([2.0] + [1.0 + 0.01 * k] * (D - 1), np.float32) for k in range(n)]


def flip_two_to_half(bag: Path, frames: range) -> int:
    """In the storage file, turn sensor 0's 2.0 m into 0.5 m in `frames`: one byte each
    (float32 little-endian 0x40000000 -> 0x3F000000). Returns the bytes flipped."""
    file = storage_file(bag)
    data = bytearray(file.read_bytes())
    for k in frames:
        raw = frame_cdr(k, steady_frames()[k])
        at = data.find(raw)
        assert at >= 0 and data.find(raw, at + 1) < 0, "each frame's bytes are on disk once"
        top = at + len(raw) - 4 * D + 3  # the high byte of ranges[0]
        assert data[top] == 0x40
        data[top] = 0x3F
    file.write_bytes(bytes(data))
    assert struct.unpack("<f", bytes([0, 0, 0, 0x3F]))[0] == HALF_M
    return len(frames)


def decoded_without_checks(bag: Path) -> list[float]:
    """Sensor 0 of every RangeArray, read from the MCAP with no CRC check at all."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    out, channel = [], None
    with storage_file(bag).open("rb") as f:
        for record in StreamReader(f, validate_crcs=False).records:
            if isinstance(record, Channel) and record.topic == RANGES:
                channel = record.id
            elif isinstance(record, Message) and record.channel_id == channel:
                out.append(float(STORE.deserialize_cdr(record.data, TYPES[RANGES]).ranges[0]))
    return out


def quietly(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("error", BagWarning)
        return fn(*args, **kwargs)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_without_checksums_flipped_bytes_train_silently(tmp_path, storage):
    """The attack as it worked: a bag with no checksums (rosbags' writer, the old recorder)."""
    bag = record_without_checksums(tmp_path / "old", steady_frames(), storage)
    assert flip_two_to_half(bag, range(20, 40)) == 20
    obs, _a, stats = quietly(read_imitation, bag)  # no warning at all
    assert stats["frames"] == 60 and stats["damage"] == []
    assert (obs[:, 0] == normalize(np.full(D, HALF_M), LAYOUT)[0]).sum() == 20
    # 0.5 m is a valid reading: the policy's own guard cannot tell it from a real one.
    assert FrameGuard(LAYOUT).check(np.r_[HALF_M, np.ones(D - 1)]).reason is Reason.GREEDY
    # What can be said is that nothing was verified.
    assert len(stats["unchecked"]) == 1 and storage_file(bag).name in stats["unchecked"][0]


def test_recorded_mcap_chunks_carry_crcs(tmp_path):
    from mcap.reader import make_reader
    from mcap.records import Chunk, DataEnd
    from mcap.stream_reader import StreamReader

    bag = record(tmp_path / "b", steady_frames(), flush_every=20)
    with storage_file(bag).open("rb") as f:
        records = list(StreamReader(f, emit_chunks=True).records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    assert len(chunks) == 3
    assert all(c.uncompressed_crc == zlib.crc32(c.data) != 0 for c in chunks)
    assert next(r for r in records if isinstance(r, DataEnd)).data_section_crc != 0
    with storage_file(bag).open("rb") as f:  # the mcap package checks them and decodes
        from mcap_ros2.decoder import DecoderFactory

        got = [m.ranges[0] for _s, c, _m, m in make_reader(
            f, validate_crcs=True, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
            if c.topic == RANGES]
    assert got == [2.0] * 60
    _o, _a, stats = quietly(read_imitation, bag)
    assert stats["frames"] == 60 and stats["unchecked"] == []


def test_flipped_bytes_in_an_mcap_chunk_are_damage_not_data(tmp_path):
    bag = record(tmp_path / "b", steady_frames(), flush_every=20)  # 3 chunks of 20 frames
    flip_two_to_half(bag, range(20, 40))  # all in the second chunk
    # The bytes do say 0.5 m: read with no check, the attack succeeds.
    assert decoded_without_checks(bag).count(HALF_M) == 20
    with pytest.warns(BagWarning, match="fails its check.*crc validation failed") as said:
        obs, _a, stats = read_imitation(bag)
    assert "its 40 messages" in str(said[0].message)  # 20 frames and their 20 actions
    assert stats["frames"] == 40 and len(stats["damage"]) == 1
    np.testing.assert_array_equal(obs[:, 0], np.float32(TWO_M / MAXR[0]))  # no 0.5 m trained on
    with pytest.raises(BagError, match="fails its check"):
        read_imitation(bag, on_damage="raise")


def test_damage_outside_the_chunks_fails_the_data_section_crc(tmp_path):
    bag = record(tmp_path / "b", steady_frames(), flush_every=20)
    file = storage_file(bag)
    data = bytearray(file.read_bytes())
    at = data.index(b"serialized_metadata")  # the rosbag2 metadata record, after the chunks
    at = data.index(b"message_count", at)
    data[at] ^= 0x01
    file.write_bytes(bytes(data))
    with pytest.warns(BagWarning, match="data section fails its CRC-32 outside the message"):
        _o, _a, stats = read_imitation(bag)
    assert stats["frames"] == 60  # every message passed its chunk's CRC


def test_a_damaged_first_chunk_costs_its_own_messages_only(tmp_path):
    """The first chunk also holds the channel definitions: the summary still has them."""
    bag = record(tmp_path / "b", steady_frames(), flush_every=20)
    flip_two_to_half(bag, range(0, 20))
    with pytest.warns(BagWarning, match="fails its check"):
        # The SensorLayout message was in that chunk too: give the layout.
        obs, _a, stats = read_imitation(bag, layout=LAYOUT)
    assert stats["frames"] == 40
    np.testing.assert_array_equal(obs[:, 0], np.float32(TWO_M / MAXR[0]))


def test_flipped_bytes_in_sqlite3_rows_are_damage_not_data(tmp_path):
    import sqlite3

    bag = record(tmp_path / "b", steady_frames(), "sqlite3")
    flip_two_to_half(bag, range(20, 40))
    with sqlite3.connect(storage_file(bag)) as conn:  # the bytes do say 0.5 m
        blobs = [bytes(r[0]) for r in conn.execute(
            "SELECT data FROM messages JOIN topics ON topics.id = topic_id WHERE name = ?",
            (RANGES,))]
    assert [STORE.deserialize_cdr(b, TYPES[RANGES]).ranges[0] for b in blobs].count(HALF_M) == 20
    with pytest.warns(BagWarning, match=f"20 messages on {RANGES} fail their CRC-32"):
        obs, _a, stats = read_imitation(bag)
    assert stats["frames"] == 40 and stats["unchecked"] == []
    np.testing.assert_array_equal(obs[:, 0], np.float32(TWO_M / MAXR[0]))
    with pytest.raises(BagError, match="CRC-32"):
        read_imitation(bag, on_damage="raise")


# ------------------------------------------------------------------ one rule for frames


SPECIALS = [10.0, 1e30, FLT_MAX, math.nan, math.inf, -math.inf, -1.0, 0.05, 6.46, 0.1524]


def awkward_frames() -> list[np.ndarray]:
    """Valid frames with 0 to 4 sensors replaced by REP 117 specials and out-of-range values,
    so that some frames have unknown sensors the policy holds, and some it refuses."""
    frames = []
    for k in range(60):
        r = 0.5 + 0.05 * np.arange(D) + 0.01 * k
        for j in range(k % 5):
            r[(k + 3 * j) % D] = SPECIALS[(k + j) % len(SPECIALS)]
        frames.append(r.astype(np.float32))
    frames[0] = np.r_[np.float32(10.0), np.full(D - 1, 1.0, np.float32)]
    return frames


def policy_view(frames, layout, **guard_args) -> list:
    """What policy_node's FrameGuard says of each frame, in order."""
    guard = FrameGuard(layout, **guard_args)
    return [guard.check(r.astype(np.float64)) for r in frames]


def test_training_sees_each_frame_as_the_policy_does(tmp_path):
    frames = awkward_frames()
    obs, actions, stats = quietly(read_imitation, record(tmp_path / "b", frames))
    # The bag's SensorLayout message (float32 limits) is the layout the model is trained, and
    # then run, with.
    assert stats["layout"].frame_ids == LAYOUT.frame_ids
    verdicts = policy_view(frames, stats["layout"])  # policy_node's defaults
    kept = [v.obs for v in verdicts if v.obs is not None]
    refused = sum(v.reason is Reason.UNKNOWN for v in verdicts)
    assert 0 < refused < len(frames) and any(v.unknown for v in verdicts if v.obs is not None)
    assert stats["frames"] == len(kept) and stats["dropped_unknown"] == refused
    np.testing.assert_array_equal(obs, np.stack(kept))  # the same inputs, bit for bit
    keep = [k for k, v in enumerate(verdicts) if v.obs is not None]
    assert actions.tolist() == [k % 4 for k in keep]  # and the same frames
    assert set(stats["unknown_readings"]) == {"NaN", "out of range"}

    # Frame 0 reads 10 m, beyond max_range: the old reader clipped it to 1.0 ("far") while the
    # policy calls the sensor unknown and, with nothing to hold, too close (0.0).
    assert normalize(frames[0], LAYOUT)[0] == 1.0
    assert obs[0, 0] == 0.0
    # Every huge finite value is unknown to both, never far.
    for value in (10.0, 1e30, FLT_MAX):
        ranges = np.r_[np.float32(value), np.ones(D - 1, np.float32)].astype(np.float64)
        assert FrameGuard(LAYOUT).check(ranges).obs[0] == 0.0


def test_max_unknown_follows_the_policy_setting(tmp_path):
    frames = awkward_frames()
    bag = record(tmp_path / "b", frames)
    for max_unknown in (0, 1, 4):
        obs, _a, stats = quietly(read_imitation, bag, layout=LAYOUT, max_unknown=max_unknown)
        kept = [v.obs for v in policy_view(frames, LAYOUT, max_unknown=max_unknown)
                if v.obs is not None]
        np.testing.assert_array_equal(obs, np.stack(kept))
        assert stats["dropped_unknown"] == len(frames) - len(kept)


# ------------------------------------------------------------------ a definition without a field


def bad_definition_mcap(path: Path) -> Path:
    """A bare MCAP whose RangeArray schema lacks `layout_version` (hand-edited .msg text)."""
    from mcap_ros2.writer import Writer as Ros2Writer

    full = {t: STORE.generate_msgdef(ty, ros_version=2)[0] for t, ty in TYPES.items()}
    edited = full[RANGES].replace("uint32 layout_version\n", "")
    assert edited != full[RANGES]
    stamp = {"sec": 1, "nanosec": 0}
    with path.open("wb") as f:
        writer = Ros2Writer(f)
        frames = writer.register_msgdef(TYPES[RANGES], edited)
        answers = writer.register_msgdef(TYPES[ACTIONS], full[ACTIONS])
        for k in range(5):
            head = {"stamp": stamp, "frame_id": "base_link"}
            writer.write_message(RANGES, frames, {"header": head, "ranges": [1.0] * D},
                                 log_time=T0 + k * MS, publish_time=T0 + k * MS)
            writer.write_message(ACTIONS, answers, {"header": head, "action": 1,
                                                    "scores": [0.0] * 4, "model_version": 0,
                                                    "source": 3, "reason": 5},
                                 log_time=T0 + k * MS + 1, publish_time=T0 + k * MS + 1)
        writer.finish()
    return path


def test_a_definition_without_a_field_names_bag_topic_and_field(tmp_path):
    bad = bad_definition_mcap(tmp_path / "bad.mcap")
    with pytest.raises(BagError) as err:
        read_imitation(bad)
    text = str(err.value)
    assert str(bad) in text and RANGES in text and "'layout_version'" in text


@pytest.mark.slow  # the CLI imports torch: ~15 s
def test_the_cli_says_so_in_one_line(tmp_path):
    bad = bad_definition_mcap(tmp_path / "bad.mcap")
    out = subprocess.run(
        [sys.executable, "-m", "navhd_bringup", "train", "--algo", "imitation", "--data",
         str(bad), "--out", str(tmp_path / "run"), "--no-progress"],
        capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out
    assert "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "layout_version" in lines[0] and RANGES in lines[0], lines
