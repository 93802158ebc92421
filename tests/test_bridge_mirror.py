"""bridge_node in mirror mode (the robot senses), as in the robot_bridge scenario, with
policy_node answering the mirrored frames.

The firmware here is a pty peer speaking the real codec (src/test/test_bridge_peer.py), because
this is what the QEMU image cannot do: the mps2-an386 board has no sonars, so the real image
never sends RangeArray frames of its own; nor can it corrupt bytes on purpose or vanish as a
USB port does. tests/test_bridge_qemu.py runs everything else against the real image.
"""

from __future__ import annotations

import struct
import sys
import threading
import time
import zlib
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "test"))

pytestmark = [pytest.mark.ros, pytest.mark.slow]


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
            ranges = [2.0, float("inf"), 1.5, 0.8, float("-inf"), 3.0, 1.0, 2.5]
            self.fw.send_ranges(ranges, ms)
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


def test_mirror_mode_publishes_the_robots_frames_and_fails_safe(untrained_checkpoint, tmp_path):
    from rosgraph import listener, nodes
    from sensor_msgs.msg import Range
    from test_bridge_peer import FakeFirmware, PtyPort

    from navhd.layout import default_layout, save_layout
    from navhd.ros import interface as ri
    from navhd.wire import Action as WireAction
    from navhd.wire import cobs_encode
    from navhd_msgs.msg import (
        Action,
        ModelUpdate,
        RangeArray,
        SensorLayout,
        Telemetry,
    )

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
    policy = {"model": str(untrained_checkpoint), "timeout": 0.5}
    try:
        with (
            nodes(("navhd", "bridge_node", bridge), ("navhd", "policy_node", policy)) as procs,
            listener() as lst,
        ):
            bridge_proc = procs[0]
            from test_bridge_qemu import ZenohTap

            tap = ZenohTap(f"tcp/127.0.0.1:{zport}", "navhd_test")
            for msg_type, topic, qos in [
                (RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS),
                (Range, ri.range_topic("sonar_right"), ri.SENSOR_QOS),
                (Action, ri.ACTION, ri.COMMAND_QOS),
                (Telemetry, ri.TELEMETRY, ri.STATUS_QOS),
                (Telemetry, "bridge_node/telemetry", ri.STATUS_QOS),
                (SensorLayout, ri.SENSOR_LAYOUT, ri.LATCHED_QOS),
            ]:
                lst.subscribe(msg_type, topic, qos)
            updates = lst.publisher(ModelUpdate, ri.MODEL_UPDATE, ri.LATCHED_QOS)

            def fw_actions() -> list:
                return [
                    a
                    for a in lst.messages(ri.ACTION)
                    if a.source == Action.SOURCE_FIRMWARE and a.reason != Action.REASON_STALE
                ]

            lst.wait_for(
                lambda: (
                    len(fw_actions()) >= 5
                    and lst.messages(ri.range_topic("sonar_right"))
                    and lst.messages(ri.TELEMETRY)
                ),
                30,
                "mirrored frames",
                procs,
            )
            # The robot's frames: host stamps, the layout's version, each sensor on its topic.
            frame = lst.messages(ri.RANGE_ARRAY)[-1]
            assert frame.layout_version == 1 and frame.header.frame_id == "base_link"
            assert frame.header.stamp.sec > 1_000_000_000
            assert list(frame.ranges)[:3] == [2.0, float("inf"), 1.5]
            r3 = lst.messages(ri.range_topic("sonar_right"))[-1]
            spec = default_layout().sensors[3]
            assert r3.range == pytest.approx(0.8) and r3.header.frame_id == "sonar_right"
            assert r3.max_range == pytest.approx(spec.max_range)
            assert lst.messages(ri.SENSOR_LAYOUT)[-1].sensors[3].frame_id == "sonar_right"
            # The firmware's Action names its frame by the same host stamp...
            stamps = {
                (f.header.stamp.sec, f.header.stamp.nanosec) for f in lst.messages(ri.RANGE_ARRAY)
            }
            assert (
                sum((a.header.stamp.sec, a.header.stamp.nanosec) in stamps for a in fw_actions())
                >= 3
            )
            # ...and policy_node on the host answers the mirrored frames too (robot_bridge).
            lst.wait_for(
                lambda: any(
                    a.source == Action.SOURCE_POLICY and a.reason == Action.REASON_GREEDY
                    for a in lst.messages(ri.ACTION)
                ),
                20,
                "policy_node greedy actions on mirrored frames",
                procs,
            )
            lst.wait_for(lambda: tap.decoded(tap.keys.range_array, RangeArray), 5, "zenoh frames")
            assert tap.decoded(tap.keys.range_array, RangeArray)[-1].layout_version == 1

            # Corrupt frames: counted by the bridge, reported, nothing lost after them.
            body = struct.pack("<BBH", WireAction.TYPE_ID, 0, 31) + WireAction().encode()
            bad_crc = cobs_encode(body + struct.pack("<I", zlib.crc32(body) ^ 1)) + b"\x00"
            fw.send_raw(bad_crc * 2)
            lst.wait_for(
                lambda: (
                    lst.messages("bridge_node/telemetry")
                    and lst.messages("bridge_node/telemetry")[-1].crc_errors == 2
                ),
                5,
                "2 CRC errors in the bridge telemetry",
                procs,
            )
            assert lst.messages("bridge_node/telemetry")[-1].frames_dropped >= 2
            lst.wait_for(lambda: "bad_crc 2" in bridge_proc.output, 5, "the diagnostic line")

            # Commands that are not for the firmware, or not valid, are refused with a reason.
            from rclpy.serialization import serialize_message

            before = len(fw.received)
            tap.z.put(tap.keys.cmd_range_array, serialize_message(RangeArray(ranges=[1.0] * 8)))
            updates.publish(
                ModelUpdate(
                    model_version=4, format=ModelUpdate.FORMAT_CHECKPOINT, data=b"ckpt", crc32=0
                )
            )
            lst.wait_for(
                lambda: (
                    "needs mode host_driven" in bridge_proc.output
                    and "not for the firmware" in bridge_proc.output
                ),
                5,
                "refusals",
                procs,
            )
            assert not any(f.msg_type == 2 for f in fw.received[before:])

            # The port vanishes: one log line, STOP (source firmware, reason stale) while down.
            sonar.pause.set()
            port.unplug()
            t_gone = time.monotonic()
            lst.wait_for(
                lambda: any(
                    t > t_gone
                    and a.reason == Action.REASON_STALE
                    and a.source == Action.SOURCE_FIRMWARE
                    for t, a in lst.timed(ri.ACTION)
                ),
                5,
                "the STOP",
                procs,
            )
            time.sleep(1.0)
            assert bridge_proc.output.count("link down") == 1
            # It comes back under the same name: relinked, frames flow again.
            port.replug()
            sonar.pause.clear()
            t_back = time.monotonic()
            lst.wait_for(
                lambda: any(t > t_back for t, _ in lst.timed(ri.RANGE_ARRAY)),
                10,
                "frames after the replug",
                procs,
            )
            assert "link up after" in bridge_proc.output
            tap.z.close()
            # Ctrl-C ends it cleanly: link thread, uploader and zenoh session closed.
            assert bridge_proc.stop() == 0, bridge_proc.output
            assert "Traceback" not in bridge_proc.output
    finally:
        sonar.close()
        fw.close()
        port.unplug()


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
