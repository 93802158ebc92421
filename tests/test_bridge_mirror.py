"""bridge_node in mirror mode (the robot senses), as in the robot_bridge scenario, with
policy_node answering the mirrored frames.

The firmware here is a pty peer speaking the real codec (src/test/test_bridge_peer.py), because
this is what the QEMU image cannot do: the mps2-an386 board has no sonars, so the real image
never sends RangeArray frames of its own; nor can it corrupt bytes on purpose or vanish as a
USB port does. tests/test_bridge_qemu.py runs everything else against the real image.

Each test starts its own peer and bridge_node (`mirror`), so one failure does not hide the next.
"""

from __future__ import annotations

import contextlib
import struct
import sys
import threading
import time
import zlib
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "test"))

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROBOT = "navhd_test"
SONAR_RANGES = [2.0, float("inf"), 1.5, 0.8, float("-inf"), 3.0, 1.0, 2.5]


class SonarLoop:
    """The peer's sense loop: a RangeArray every 0.1 s, an Action for it, Telemetry every 1 s."""

    def __init__(self, fw) -> None:
        self.fw = fw
        self.uptime_ms = 0
        self.pause = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from navhd.wire import Action, Stamp

        while not self._stop.wait(0.1):
            if self.pause.is_set():
                continue
            self.uptime_ms += 100
            ms = self.uptime_ms
            self.fw.send_ranges(SONAR_RANGES, ms)
            self.fw.send(
                Action(
                    header=Stamp(ms // 1000, ms % 1000 * 1_000_000),
                    action=1,
                    scores=[0.0, 1.0, 0.5, 0.2],
                    model_version=1,
                    source=Action.SOURCE_FIRMWARE,
                )
            )
            if ms % 1000 == 0:
                self.fw.send_telemetry(ms)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)


class Mirror:
    """A running mirror-mode bridge: the pty peer, its sonar loop, the nodes, listener, tap."""

    def __init__(self, port, fw, sonar, procs, lst, tap) -> None:
        self.port, self.fw, self.sonar = port, fw, sonar
        self.procs, self.lst, self.tap = procs, lst, tap
        self.bridge = procs[0]

    def wait_for(self, predicate, timeout: float, what: str):
        return self.lst.wait_for(predicate, timeout, what, self.procs)

    def fw_actions(self) -> list:
        from navhd.ros import interface as ri
        from navhd_msgs.msg import Action

        return [
            a
            for a in self.lst.messages(ri.ACTION)
            if a.source == Action.SOURCE_FIRMWARE and a.reason != Action.REASON_STALE
        ]

    def stale_stops(self, after: float) -> list:
        from navhd.ros import interface as ri
        from navhd_msgs.msg import Action

        return [a for t, a in self.lst.timed(ri.ACTION)
                if t > after and a.reason == Action.REASON_STALE
                and a.source == Action.SOURCE_FIRMWARE]


@contextlib.contextmanager
def mirror(tmp_path: Path, checkpoint: Path | None = None) -> Iterator[Mirror]:
    """bridge_node (and policy_node, given a checkpoint) on a fresh peer; yields once the
    robot's frames, their Actions and Telemetry come through."""
    from qemu_board import free_port
    from rosgraph import listener, nodes
    from sensor_msgs.msg import Range
    from test_bridge_peer import FakeFirmware, PtyPort
    from zenoh_tap import ZenohTap

    from navhd.layout import default_layout, save_layout
    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, RangeArray, SensorLayout, Telemetry

    layout_file = tmp_path / "layout.yaml"
    save_layout(default_layout(), layout_file)
    port = PtyPort(tmp_path)
    fw = FakeFirmware(port)
    sonar = SonarLoop(fw)
    zport = free_port()
    bridge = {
        "port": port.url,
        "mode": "mirror",
        "layout_file": str(layout_file),
        "silence_timeout": 1.0,
        "reconnect_max": 0.3,
        "zenoh_mode": "peer",
        "zenoh_listen": [f"tcp/127.0.0.1:{zport}"],
        "zenoh_multicast_scouting": False,
    }
    specs = [("navhd", "bridge_node", bridge)]
    if checkpoint is not None:
        specs.append(("navhd", "policy_node", {"model": str(checkpoint), "timeout": 0.5}))
    try:
        with nodes(*specs) as procs, listener() as lst:
            tap = ZenohTap(f"tcp/127.0.0.1:{zport}", ROBOT)
            try:
                for msg_type, topic, qos in [
                    (RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS),
                    (Range, ri.range_topic("sonar_right"), ri.SENSOR_QOS),
                    (Action, ri.ACTION, ri.COMMAND_QOS),
                    (Telemetry, ri.TELEMETRY, ri.STATUS_QOS),
                    (Telemetry, "bridge_node/telemetry", ri.STATUS_QOS),
                    (SensorLayout, ri.SENSOR_LAYOUT, ri.LATCHED_QOS),
                ]:
                    lst.subscribe(msg_type, topic, qos)
                running = Mirror(port, fw, sonar, procs, lst, tap)
                running.wait_for(
                    lambda: (
                        len(running.fw_actions()) >= 5
                        and lst.messages(ri.range_topic("sonar_right"))
                        and lst.messages(ri.TELEMETRY)
                        and tap.samples  # the zenoh session is up both ways
                    ),
                    30,
                    "mirrored frames on ROS and zenoh",
                )
                yield running
            finally:
                tap.close()
    finally:
        sonar.close()
        fw.close()
        port.unplug()


def test_the_robots_frames_are_published_with_host_stamps(tmp_path):
    """Host stamps, the layout's version, each sensor on its topic, the Action of each frame."""
    from navhd.layout import default_layout
    from navhd.ros import interface as ri

    with mirror(tmp_path) as m:
        lst = m.lst
        frame = lst.messages(ri.RANGE_ARRAY)[-1]
        assert frame.layout_version == 1 and frame.header.frame_id == "base_link"
        assert frame.header.stamp.sec > 1_000_000_000
        assert list(frame.ranges)[:3] == SONAR_RANGES[:3]
        r3 = lst.messages(ri.range_topic("sonar_right"))[-1]
        spec = default_layout().sensors[3]
        assert r3.range == pytest.approx(0.8) and r3.header.frame_id == "sonar_right"
        assert r3.max_range == pytest.approx(spec.max_range)
        assert lst.messages(ri.SENSOR_LAYOUT)[-1].sensors[3].frame_id == "sonar_right"

        # The firmware's Action names its frame by the same host stamp.
        def stamped() -> int:
            stamps = {(f.header.stamp.sec, f.header.stamp.nanosec)
                      for f in lst.messages(ri.RANGE_ARRAY)}
            return sum((a.header.stamp.sec, a.header.stamp.nanosec) in stamps
                       for a in m.fw_actions())

        m.wait_for(lambda: stamped() >= 3, 10, "3 firmware actions naming their frame")


def test_the_robots_frames_are_mirrored_on_zenoh(tmp_path):
    from navhd_msgs.msg import RangeArray

    with mirror(tmp_path) as m:
        tap = m.tap
        m.wait_for(lambda: tap.decoded(tap.keys.range_array, RangeArray), 5, "zenoh frames")
        assert tap.decoded(tap.keys.range_array, RangeArray)[-1].layout_version == 1


def test_policy_node_answers_the_mirrored_frames(tmp_path, untrained_checkpoint):
    """robot_bridge: the robot senses, policy_node on the host answers."""
    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action

    with mirror(tmp_path, untrained_checkpoint) as m:
        m.wait_for(
            lambda: any(
                a.source == Action.SOURCE_POLICY and a.reason == Action.REASON_GREEDY
                for a in m.lst.messages(ri.ACTION)
            ),
            30,
            "policy_node greedy actions on mirrored frames",
        )


def test_corrupt_frames_are_counted_and_reported(tmp_path):
    from navhd.wire import Action as WireAction
    from navhd.wire import cobs_encode

    with mirror(tmp_path) as m:
        body = struct.pack("<BBH", WireAction.TYPE_ID, 0, 31) + WireAction().encode()
        bad_crc = cobs_encode(body + struct.pack("<I", zlib.crc32(body) ^ 1)) + b"\x00"
        m.fw.send_raw(bad_crc * 2)

        def bridge_telemetry():
            return m.lst.messages("bridge_node/telemetry")[-1:]

        m.wait_for(lambda: [t for t in bridge_telemetry() if t.crc_errors == 2], 5,
                   "2 CRC errors in the bridge telemetry")
        assert bridge_telemetry()[0].frames_dropped >= 2
        m.wait_for(lambda: "bad_crc 2" in m.bridge.output, 5, "the diagnostic line")
        # nothing lost after them: frames and their Actions keep coming
        n = len(m.fw_actions())
        m.wait_for(lambda: len(m.fw_actions()) >= n + 3, 5, "3 more firmware actions")


def test_commands_not_for_the_firmware_are_refused_with_a_reason(tmp_path):
    from waiting import resend_until

    from navhd.ros import interface as ri
    from navhd_msgs.msg import ModelUpdate, RangeArray

    with mirror(tmp_path) as m:
        before = len(m.fw.received)
        resend_until(lambda: m.tap.put(m.tap.keys.cmd_range_array, RangeArray(ranges=[1.0] * 8)),
                     lambda: "needs mode host_driven" in m.bridge.output, 10,
                     "the zenoh frame refused", m.procs, period=0.5)
        updates = m.lst.publisher(ModelUpdate, ri.MODEL_UPDATE, ri.LATCHED_QOS)
        updates.publish(  # latched and reliable: sent once
            ModelUpdate(model_version=4, format=ModelUpdate.FORMAT_CHECKPOINT, data=b"ckpt",
                        crc32=0)
        )
        m.wait_for(lambda: "not for the firmware" in m.bridge.output, 10,
                   "the checkpoint update refused")
        assert not any(f.msg_type == 2 for f in m.fw.received[before:])


def test_unplugging_fails_safe_and_replugging_relinks(tmp_path):
    """The port vanishes: one log line, STOP (source firmware, reason stale) while down; it comes
    back under the same name: relinked, frames flow again."""
    from navhd.ros import interface as ri

    with mirror(tmp_path) as m:
        m.sonar.pause.set()
        m.port.unplug()
        t_gone = time.monotonic()
        # STOPs come every 0.5 s while down: 3 span ~1 s, several reconnect attempts (0.3 s max).
        m.wait_for(lambda: len(m.stale_stops(t_gone)) >= 3, 10, "3 fail-safe STOPs")
        assert m.bridge.output.count("link down") == 1
        m.port.replug()
        m.sonar.pause.clear()
        t_back = time.monotonic()
        m.wait_for(lambda: any(t > t_back for t, _ in m.lst.timed(ri.RANGE_ARRAY)), 10,
                   "frames after the replug")
        assert "link up after" in m.bridge.output


def test_ctrl_c_stops_the_mirror_bridge_cleanly(tmp_path):
    """Link thread, uploader and zenoh session closed."""
    with mirror(tmp_path) as m:
        m.tap.close()
        assert m.bridge.stop() == 0, m.bridge.output
        assert "Traceback" not in m.bridge.output
