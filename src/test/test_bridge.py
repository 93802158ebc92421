"""The ROS-free bridge core: chunking, key space, stamps, and the serial link over a real pty
(a stand-in firmware on the master side speaks the real codec; see test_bridge_peer.py)."""

from __future__ import annotations

import math
import threading
import time
import zlib

import numpy as np
import pytest
from test_bridge_peer import FakeFirmware, PtyPort

from navhd.bridge import (
    BridgeLink,
    KeySpace,
    LinkConfig,
    LinkEvents,
    LinkState,
    StampMap,
    UpdateRefused,
    check_blob,
    chunk_blob,
    reassemble,
    robot_from_namespace,
)
from navhd.export.fixed_point import quantize_navhd, to_blob
from navhd.wire import Action, Hello, ModelChunk, RangeArray, Stamp, Status, encode_frame


def make_blob(version: int, d: int = 8, n: int = 64, seed: int = 0) -> bytes:
    rng = np.random.default_rng(seed)
    fixed = quantize_navhd(
        rng.normal(size=(n, d)),
        rng.uniform(0, 2 * math.pi, n),
        rng.normal(size=(4, n)),
        np.full(d, 3.0),
        version=version,
    )
    return to_blob(fixed)


# --- chunking -----------------------------------------------------------------------------
def test_chunks_cover_the_blob_in_order_and_reassemble():
    blob = make_blob(3)
    chunks = chunk_blob(3, blob)
    assert len(chunks) == math.ceil(len(blob) / ModelChunk.MAX_CHUNK)
    assert [c.offset for c in chunks] == list(range(0, len(blob), ModelChunk.MAX_CHUNK))
    assert all(len(c.data) == ModelChunk.MAX_CHUNK for c in chunks[:-1])
    assert {(c.model_version, c.total_size, c.crc32) for c in chunks} == {
        (3, len(blob), zlib.crc32(blob))
    }
    assert reassemble(chunks) == blob
    for c in chunks:  # every chunk fits one wire frame
        encode_frame(ModelChunk.TYPE_ID, 0, c)
    with pytest.raises(ValueError, match="expected"):
        reassemble(chunks[:1] + chunks[2:])
    with pytest.raises(ValueError):
        chunk_blob(3, blob, chunk_size=ModelChunk.MAX_CHUNK + 1)
    with pytest.raises(ValueError):
        chunk_blob(3, b"")


def test_check_blob_refuses_what_the_firmware_would_refuse():
    blob = make_blob(4)
    crc = zlib.crc32(blob)
    assert check_blob(4, blob, crc, num_sensors=8).model.d == 8
    cases = {
        "CRC mismatch": (4, blob, crc ^ 1, 8),
        "says version 4": (5, blob, crc, 8),
        "takes 8 sensors": (4, blob, crc, 16),
        "empty": (4, b"", 0, 8),
        "not a valid": (4, b"\x01" * 64, zlib.crc32(b"\x01" * 64), 8),
    }
    for words, args in cases.items():
        with pytest.raises(UpdateRefused, match=words):
            check_blob(*args)
    with pytest.raises(UpdateRefused, match="exceeds"):
        check_blob(4, blob, crc, max_size=len(blob) - 1)


# --- keys and stamps ----------------------------------------------------------------------
def test_key_space_names_one_robot_and_refuses_wildcards():
    keys = KeySpace("microbot")
    assert keys.range_array == "navhd/microbot/range_array"
    assert keys.cmd_model_update == "navhd/microbot/cmd/model_update"
    assert keys.all == "navhd/microbot/**"
    assert robot_from_namespace("/microbot") == "microbot"
    assert robot_from_namespace("/lab/bot2") == "lab_bot2"
    assert robot_from_namespace("/") == "microbot"
    for bad in ("a/b", "*", "x$y", "", "r?"):
        with pytest.raises(ValueError):
            KeySpace(bad)


def test_stamp_map_gives_an_action_its_frame_host_stamp():
    sm = StampMap(depth=2)
    host = sm.restamp(Stamp(0, 200_000_000), Stamp(1_700_000_000, 5))
    assert sm.answer(Stamp(0, 200_000_000)) == host
    assert sm.answer(Stamp(1_700_000_001, 0)) == Stamp(1_700_000_001, 0)  # host-driven: as is
    sm.restamp(Stamp(0, 400_000_000), Stamp(2, 0))
    sm.restamp(Stamp(0, 600_000_000), Stamp(3, 0))
    assert sm.answer(Stamp(0, 200_000_000)) == Stamp(0, 200_000_000)  # forgotten (depth 2)


# --- the link over a pty --------------------------------------------------------------------
class Recorder:
    """The link's events in order; `wait` blocks on a condition notified at each one."""

    def __init__(self) -> None:
        self.cond = threading.Condition()  # an RLock: predicates may call `of`
        self.log: list[tuple[str, object]] = []

    def __call__(self, kind: str):
        def keep(x) -> None:
            with self.cond:
                self.log.append((kind, x))
                self.cond.notify_all()

        return keep

    def of(self, kind: str) -> list:
        with self.cond:
            return [x for k, x in self.log if k == kind]

    def wait(self, predicate, timeout: float = 5.0, what: str = "") -> None:
        with self.cond:
            if not self.cond.wait_for(predicate, timeout):
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def events(self) -> LinkEvents:
        return LinkEvents(
            on_up=self("up"),
            on_down=self("down"),
            on_hello=self("hello"),
            on_range_array=self("range_array"),
            on_action=self("action"),
            on_telemetry=self("telemetry"),
            on_error=self("error"),
        )


def more_attempts(link: BridgeLink, n: int, timeout: float = 5.0) -> None:
    """Wait until the link has started `n` more connections than now: the `n - 1` before the
    last one have failed and been reported, or not, by then."""
    target = link.stats.connect_attempts + n
    assert link.wait_for(lambda: link.stats.connect_attempts >= target, timeout), (
        f"{link.stats.connect_attempts} connection attempts, waited for {target}"
    )


@pytest.fixture
def pty_link(tmp_path):
    port = PtyPort(tmp_path)
    fw = FakeFirmware(port)
    rec = Recorder()
    link = BridgeLink(
        LinkConfig(
            port.url,
            expected_sensors=8,
            silence_timeout=0.6,
            handshake_timeout=0.5,
            reconnect_min=0.05,
            reconnect_max=0.2,
            chunk_gap=0.0,
            answer_timeout=0.5,
        ),
        rec.events(),
        clock=lambda: Stamp(1_700_000_000, 0),
    )
    link.start()
    yield port, fw, rec, link
    link.close()
    fw.close()
    port.unplug()


def test_handshake_then_frames_both_ways(pty_link):
    port, fw, rec, link = pty_link
    assert link.wait_up(3)
    assert link.firmware.num_sensors == 8 and rec.of("up")
    assert link.send(RangeArray(Stamp(1_700_000_000, 42), 1, [2.0] * 8))
    rec.wait(lambda: rec.of("action"), what="an action")
    a = rec.of("action")[0]
    assert a.action == Action.FORWARD and a.header == Stamp(1_700_000_000, 42)
    # The firmware's own frames get host stamps, and its Action for them the same one.
    fw.send_ranges([0.3] * 8, uptime_ms=1200)
    fw.send(
        Action(
            header=Stamp(1, 200_000_000), action=Action.FORWARD_LEFT, source=Action.SOURCE_FIRMWARE
        )
    )
    fw.send_telemetry(uptime_ms=1300)
    rec.wait(lambda: len(rec.of("action")) == 2 and rec.of("telemetry"), what="frames")
    assert rec.of("range_array")[0].header == Stamp(1_700_000_000, 0)
    assert rec.of("action")[1].header == Stamp(1_700_000_000, 0)
    assert rec.of("telemetry")[0].uptime_ms == 1300
    assert link.stats.dropped == 0 and link.stats.link_losses == 0


def test_corrupt_frames_are_counted_and_the_link_stays_up(pty_link):
    port, fw, rec, link = pty_link
    assert link.wait_up(3)
    good = encode_frame(Action.TYPE_ID, 0, Action(action=Action.FORWARD))
    flipped = bytearray(good)
    flipped[5] ^= 0x10  # inside the payload: the CRC catches it
    fw.send_raw(bytes(flipped))
    # a length field shorter than the payload, with a correct CRC over both
    import struct

    from navhd.wire import cobs_encode

    body = struct.pack("<BBH", Action.TYPE_ID, 1, 5) + Action().encode()
    fw.send_raw(cobs_encode(body + struct.pack("<I", zlib.crc32(body))) + b"\x00")
    body = struct.pack("<BBH", 77, 2, 0)  # no message has type 77
    fw.send_raw(cobs_encode(body + struct.pack("<I", zlib.crc32(body))) + b"\x00")
    fw.send_raw(b"\x05\x01\x02\x00")  # COBS block shorter than header + CRC
    fw.send_raw(bytes(range(1, 256)) * 3 + b"\x00")  # longer than any frame
    fw.send(Action(action=Action.FORWARD_RIGHT))
    rec.wait(lambda: rec.of("action"), what="the good frame after the bad ones")
    errors = link.stats.errors
    assert errors[Status.BAD_CRC] == 1 and errors[Status.BAD_LENGTH] == 1
    assert errors[Status.UNKNOWN_TYPE] == 1 and errors[Status.TRUNCATED] == 1
    assert errors[Status.OVERSIZE] == 1
    assert len(rec.of("error")) == 5 and link.state is LinkState.UP
    assert rec.of("action")[0].action == Action.FORWARD_RIGHT
    assert "bad_crc 1" in link.stats.summary()


def test_silence_drops_the_link_once_then_it_comes_back(pty_link):
    port, fw, rec, link = pty_link
    assert link.wait_up(3)
    fw.silent = True
    rec.wait(lambda: rec.of("down"), 3, "link down")
    down = rec.of("down")[0]
    assert down.kind == "silent" and link.state is not LinkState.UP
    more_attempts(link, 3)  # two more reconnects fail the handshake: still reported once
    assert len(rec.of("down")) == 1 and link.stats.link_losses == 1
    assert link.stats.connects == 1
    fw.silent = False
    assert link.wait_up(3)
    assert len(rec.of("up")) == 2 and link.stats.connects == 2


def test_a_stalled_host_is_not_taken_for_a_silent_firmware(tmp_path):
    """The link thread held up in a callback for 3x the silence timeout, while the firmware
    keeps talking: its frames wait in the port, and the link stays up (it dropped here before:
    the host's own pause counted as the firmware's silence)."""
    port = PtyPort(tmp_path)
    fw = FakeFirmware(port)
    rec = Recorder()
    held, release = threading.Event(), threading.Event()

    def slow_telemetry(t) -> None:
        if not held.is_set():
            held.set()
            release.wait(10)
        rec("telemetry")(t)

    events = rec.events()
    events.on_telemetry = slow_telemetry
    link = BridgeLink(LinkConfig(port.url, expected_sensors=8, silence_timeout=0.3,
                                 handshake_timeout=0.5, reconnect_min=0.05, reconnect_max=0.2),
                      events)
    link.start()
    try:
        assert link.wait_up(3)
        fw.send_telemetry(uptime_ms=1000)
        assert held.wait(5), "the telemetry callback was never called"
        stalled_until = time.monotonic() + 3 * 0.3
        uptime = 1000
        while time.monotonic() < stalled_until:  # the firmware talks while the host is stuck
            uptime += 100
            fw.send_telemetry(uptime_ms=uptime)
            release.wait(0.05)  # paces the peer; `release` is set only below
        release.set()
        rec.wait(lambda: any(t.uptime_ms == uptime for t in rec.of("telemetry")), 5,
                 "the telemetry sent during the stall")
        assert rec.of("down") == [] and link.state is LinkState.UP
        assert link.stats.link_losses == 0 and link.stats.connects == 1
    finally:
        link.close()
        fw.close()
        port.unplug()


def test_a_vanished_port_is_reported_once_and_reopened_when_it_returns(pty_link):
    port, fw, rec, link = pty_link
    assert link.wait_up(3)
    port.unplug()
    rec.wait(lambda: rec.of("down"), 3, "link down")
    assert rec.of("down")[0].kind == "port"
    assert not link.send(RangeArray(Stamp(0, 0), 1, [1.0] * 8))
    assert link.stats.not_sent == 1
    more_attempts(link, 3)  # two more reopen attempts fail ("open"), not reported again
    assert len(rec.of("down")) == 1 and link.last_down.kind == "open"
    port.replug()
    assert link.wait_up(3)
    assert link.send(RangeArray(Stamp(0, 7), 1, [1.0] * 8))
    rec.wait(lambda: rec.of("action"), what="an action after the replug")


def test_a_firmware_speaking_another_protocol_is_refused(tmp_path):
    port = PtyPort(tmp_path)
    other = Hello.PROTOCOL_VERSION + 1
    fw = FakeFirmware(port, protocol_version=other)
    rec = Recorder()
    link = BridgeLink(LinkConfig(port.url, reconnect_min=0.05, reconnect_max=0.1), rec.events())
    link.start()
    try:
        rec.wait(lambda: rec.of("down"), 3, "a refusal")
        more_attempts(link, 3)  # refused again twice, not reported again
        assert link.state is not LinkState.UP and not rec.of("up")
        downs = rec.of("down")
        assert len(downs) == 1 and downs[0].kind == "refused"
        assert f"protocol {other}" in downs[0].detail
        assert f"bridge {Hello.PROTOCOL_VERSION}" in downs[0].detail
    finally:
        link.close()
        fw.close()
        port.unplug()
    link = BridgeLink(LinkConfig(port.url, expected_sensors=8))
    hello = Hello(protocol_version=Hello.PROTOCOL_VERSION, num_sensors=16, num_actions=4)
    assert "takes 16 sensors" in link.mismatch(hello)
    hello.num_sensors = 0  # no model yet: a model update can still fix that
    assert link.mismatch(hello) is None
    hello.num_actions = 3
    assert "3 actions" in link.mismatch(hello)


def test_model_upload_succeeds_and_a_lost_chunk_is_retried(pty_link):
    port, fw, rec, link = pty_link
    assert link.wait_up(3)
    blob = make_blob(5)
    progress = []
    result = link.upload_model(5, blob, progress=lambda done, total: progress.append(done))
    assert result.ok and result.attempts == 1, result
    assert fw.model_version == 5 and progress[-1] == len(blob)
    assert reassemble(fw.chunks) == blob
    # A chunk lost on the way: the firmware refuses at the gap, the bridge starts over.
    fw.chunks.clear()
    fw.refuse_chunk_at = 2 * ModelChunk.MAX_CHUNK
    blob6 = make_blob(6, seed=1)
    link.config.chunk_gap = 0.02  # time for the refusal to come back before the last chunk
    result = link.upload_model(6, blob6)
    assert result.ok and result.attempts == 2, result
    assert link.stats.upload_attempts == 3
    assert fw.model_version == 6
    offsets = [c.offset for c in fw.chunks]
    n_chunks = len(chunk_blob(6, blob6))
    assert offsets.count(0) == 2 and offsets.index(0, 1) < n_chunks - 2  # stopped early
    assert offsets[offsets.index(0, 1) :] == [c.offset for c in chunk_blob(6, blob6)]
    # A blob the firmware cannot take (corrupted after the check) is not retried forever.
    bad = bytearray(make_blob(7))
    bad[40] ^= 1
    result = link.upload_model(7, bytes(bad), attempts=2)
    assert not result.ok and "kept model v6" in result.detail and result.attempts == 2
    assert result.refused and link.stats.upload_attempts == 5


def test_a_late_handshake_hello_is_not_taken_for_the_verdict(tmp_path):
    port = PtyPort(tmp_path)
    fw = FakeFirmware(port)
    fw.second_hello_after = 0.15
    link = BridgeLink(LinkConfig(port.url, chunk_gap=0.05, answer_timeout=0.5))
    link.start()
    try:
        assert link.wait_up(3)
        result = link.upload_model(5, make_blob(5), attempts=1)  # at once, the Hello still due
        assert result.ok, result
        assert fw.model_version == 5
    finally:
        link.close()
        fw.close()
        port.unplug()


def test_upload_waits_for_the_link_and_gives_up_when_it_stays_down(tmp_path):
    link = BridgeLink(
        LinkConfig(
            str(tmp_path / "nothing"),
            handshake_timeout=0.2,
            reconnect_min=0.05,
            reconnect_max=0.05,
        )
    )
    link.start()
    try:
        result = link.upload_model(2, make_blob(2), attempts=2)
        assert not result.ok and "down" in result.detail and not result.refused
        assert link.last_down.kind == "open"
    finally:
        link.close()


# --- zenoh -------------------------------------------------------------------------------
def test_zenoh_config_refuses_bad_settings():
    from navhd.bridge.zenoh_mirror import zenoh_config

    with pytest.raises(ValueError, match="mode"):
        zenoh_config("mesh")
    with pytest.raises(ValueError, match="protocol"):
        zenoh_config("peer", connect=["127.0.0.1:7447"])


def test_zenoh_mirror_puts_and_subscribes_between_two_real_sessions():
    import socket

    from navhd.bridge.zenoh_mirror import ZenohMirror, zenoh_config

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    keys = KeySpace("unit")
    a = ZenohMirror(
        zenoh_config("peer", listen=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False)
    )
    b = ZenohMirror(
        zenoh_config("peer", connect=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False)
    )
    rec = Recorder()
    try:
        b.subscribe(keys.all, lambda k, p: rec("sample")((k, p)))
        for _ in range(100):  # put until the subscription has propagated (at most 5 s)
            a.put(keys.action, b"\x00\x01CDR")
            with rec.cond:
                if rec.cond.wait_for(lambda: rec.of("sample"), 0.05):
                    break
        a.put(keys.telemetry, b"t")
        rec.wait(lambda: (keys.telemetry, b"t") in rec.of("sample"), 3, "the telemetry sample")
        assert rec.of("sample")[0] == (keys.action, b"\x00\x01CDR")
    finally:
        b.close()
        a.close()


# --- bridge_node's parameters --------------------------------------------------------------
def test_bridge_node_parameters_take_a_bare_yaml_off_and_empty_lists(tmp_path):
    import rclpy
    from rclpy.node import Node

    from navhd.nodes.bridge_node import PARAMS
    from navhd.ros.params import ParameterError, declare

    def declared(yaml_lines: str) -> dict:
        path = tmp_path / "bridge.yaml"
        path.write_text("/**/bridge_node:\n  ros__parameters:\n" + yaml_lines)
        context = rclpy.Context()
        rclpy.init(args=["--ros-args", "--params-file", str(path)], context=context)
        node = Node("bridge_node", context=context)
        try:
            return declare(node, PARAMS)
        finally:
            node.destroy_node()
            rclpy.shutdown(context=context)

    p = declared("    zenoh_mode: off\n    zenoh_connect: []\n    baud: 9600\n")
    assert p["zenoh_mode"] == "off" and p["zenoh_connect"] == [] and p["baud"] == 9600
    p = declared("    zenoh_connect: ['tcp/127.0.0.1:7447']\n    mode: host_driven\n")
    assert p["zenoh_mode"] == "peer" and p["zenoh_connect"] == ["tcp/127.0.0.1:7447"]
    with pytest.raises(ParameterError, match="zenoh_mode"):
        declared("    zenoh_mode: mesh\n")
    with pytest.raises(ParameterError, match="silence_timeout"):
        declared("    silence_timeout: 0.0\n")
