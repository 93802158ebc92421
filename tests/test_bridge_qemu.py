"""The closed loop with the REAL firmware image under QEMU (mps2-an386, UART0 on a TCP socket):

    sim_node --range_array--> bridge_node (host_driven) --serial--> firmware (QEMU)
    sim_node <----action----- bridge_node <--Action frames-------- firmware
                                   └── zenoh navhd/<robot>/** ──> a zenoh subscriber in this test

sim_node, bridge_node and this test's listener are separate processes talking DDS; the zenoh
subscriber is a real zenoh session connected to the bridge's. Model updates go over ROS and over
zenoh; killing QEMU is the port vanishing, starting it again is a firmware reboot.
"""

from __future__ import annotations

import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent / "firmware"))

pytestmark = [pytest.mark.ros, pytest.mark.firmware, pytest.mark.slow]


class Qemu:
    """The firmware image booted under qemu-system-arm, its UART0 served on 127.0.0.1:port."""

    def __init__(self, image: Path, port: int) -> None:
        self.image, self.port = image, port
        self.proc: subprocess.Popen | None = None

    def start(self) -> None:
        self.proc = subprocess.Popen(
            [
                "qemu-system-arm",
                "-M",
                "mps2-an386",
                "-display",
                "none",
                "-monitor",
                "none",
                "-kernel",
                str(self.image),
                "-serial",
                f"tcp:127.0.0.1:{self.port},server=on,wait=on,nodelay=on",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)


@pytest.fixture
def firmware_image() -> Path:
    from fw_support import build_image, need

    need("qemu-system-arm")
    return build_image("mps2-an386", "navhd_fw")


def export_blob(checkpoint: Path, out: Path, version: int) -> bytes:
    """A FORMAT_FIXED_POINT blob the way `navhd export` makes it."""
    from navhd_sim.rollouts import simulated_ranges

    from navhd.export.exporter import export_checkpoint

    report = export_checkpoint(checkpoint, out, version=version, frames=simulated_ranges,
                               observations=200)
    return Path(report.blob).read_bytes()


def fixed_update(version: int, blob: bytes, crc: int | None = None):
    from navhd_msgs.msg import ModelUpdate

    return ModelUpdate(
        model_version=version,
        format=ModelUpdate.FORMAT_FIXED_POINT,
        data=blob,
        crc32=zlib.crc32(blob) if crc is None else crc,
    )


class ZenohTap:
    """A zenoh peer connected to the bridge, keeping every sample of the robot's keys."""

    def __init__(self, endpoint: str, robot: str) -> None:
        from navhd.bridge import KeySpace
        from navhd.bridge.zenoh_mirror import ZenohMirror, zenoh_config

        self.keys = KeySpace(robot)
        self.samples: list[tuple[float, str, bytes]] = []
        self.z = ZenohMirror(zenoh_config("peer", connect=[endpoint], multicast_scouting=False))
        self.z.subscribe(self.keys.all, lambda k, p: self.samples.append((time.monotonic(), k, p)))

    def decoded(self, key: str, msg_type) -> list:
        from rclpy.serialization import deserialize_message

        return [deserialize_message(p, msg_type) for _, k, p in list(self.samples) if k == key]


def test_sim_drives_the_qemu_firmware_through_the_bridge(
    firmware_image, untrained_checkpoint, tmp_path
):
    from fw_support import free_port, shipped_blob
    from rosgraph import listener, nodes

    from navhd.export.fixed_point import decide, from_blob
    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, Hello, ModelUpdate, RangeArray, Telemetry, Transition

    uart, zport = free_port(), free_port()
    qemu = Qemu(firmware_image, uart)
    qemu.start()
    bridge = {
        "port": f"socket://127.0.0.1:{uart}",
        "mode": "host_driven",
        "num_sensors": 8,
        "silence_timeout": 1.5,
        "reconnect_max": 0.5,
        "zenoh_mode": "peer",
        "zenoh_listen": [f"tcp/127.0.0.1:{zport}"],
        "zenoh_multicast_scouting": False,
    }
    sim = {"seed": 3, "time_scale": 2.0, "per_sensor_topics": False, "action_timeout": 1.0}
    try:
        with (
            nodes(("navhd_sim", "sim_node", sim), ("navhd", "bridge_node", bridge)) as procs,
            listener() as lst,
        ):
            bridge_proc = procs[1]
            tap = ZenohTap(f"tcp/127.0.0.1:{zport}", "navhd_test")
            lst.subscribe(RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS)
            lst.subscribe(Action, ri.ACTION, ri.COMMAND_QOS)
            lst.subscribe(Telemetry, ri.TELEMETRY, ri.STATUS_QOS)
            lst.subscribe(Transition, ri.TRANSITION, ri.TRANSITION_QOS)
            lst.subscribe(Telemetry, "bridge_node/telemetry", ri.STATUS_QOS)
            lst.subscribe(Hello, "bridge_node/hello", ri.LATCHED_QOS)
            updates = lst.publisher(ModelUpdate, ri.MODEL_UPDATE, ri.LATCHED_QOS)

            def fw_actions(version: int | None = None) -> list:
                return [
                    a
                    for a in lst.messages(ri.ACTION)
                    if a.source == Action.SOURCE_FIRMWARE
                    and a.reason != Action.REASON_STALE
                    and (version is None or a.model_version == version)
                ]

            def with_frames(actions):
                frames = {
                    (f.header.stamp.sec, f.header.stamp.nanosec): f
                    for f in lst.messages(ri.RANGE_ARRAY)
                }
                # best-effort sensor topic: the listener may miss a frame (or join late)
                return [
                    (a, frames[(a.header.stamp.sec, a.header.stamp.nanosec)])
                    for a in actions
                    if (a.header.stamp.sec, a.header.stamp.nanosec) in frames
                ]

            lst.wait_for(
                lambda: len(with_frames(fw_actions())) >= 20,
                40,
                "20 firmware actions answering the sim's frames",
                procs,
            )

            # 1. Every firmware Action answers a frame the sim published, exactly as the
            #    integer reference decides it.
            model = from_blob(shipped_blob())
            for a, frame in with_frames(fw_actions()):
                want_action, want_reason, want_scores = decide(model, list(frame.ranges))
                assert (a.action, a.reason) == (want_action, want_reason)
                np.testing.assert_array_equal(np.asarray(a.scores, np.float32), want_scores)
                assert a.model_version == model.version == 1
            # ...and the sim stepped with them: the loop is closed.
            # (Only steps after the listener heard the first Action: earlier ones it missed.)
            t_first = min(t for t, a in lst.timed(ri.ACTION) if a.source == Action.SOURCE_FIRMWARE)
            time.sleep(0.5)
            sent = {a.action for a in fw_actions()}
            moving = [
                t.action
                for when, t in lst.timed(ri.TRANSITION)
                if when > t_first + 0.3 and t.action != Action.STOP
            ]
            assert moving and set(moving) <= sent, (moving, sent)

            # 1b. Bad frames reach the firmware as they are and get its fail-safe answer; a
            #     frame from zenoh (cmd/range_array) is answered like one from ROS.
            from rclpy.serialization import serialize_message

            probe = lst.publisher(RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS)

            def answer_to(ranges, sec: int, via_zenoh: bool = False):
                frame = RangeArray(layout_version=1, ranges=ranges)
                frame.header.stamp.sec = sec

                def answered():
                    return [a for a in fw_actions() if a.header.stamp.sec == sec]

                deadline = time.monotonic() + 10
                while not answered() and time.monotonic() < deadline:  # best effort: resend
                    if via_zenoh:
                        tap.z.put(tap.keys.cmd_range_array, serialize_message(frame))
                    else:
                        probe.publish(frame)
                    time.sleep(0.2)
                assert answered(), f"no answer to {ranges}"
                return answered()[0]

            nan = float("nan")
            short = answer_to([1.0] * 5, 7)
            assert (short.action, short.reason) == (Action.STOP, Action.REASON_MALFORMED)
            unknown = answer_to([nan, nan, nan] + [1.0] * 5, 8)
            assert (unknown.action, unknown.reason) == (Action.STOP, Action.REASON_UNKNOWN)
            far = [float("inf")] * 4 + [3.0] * 4
            via_z = answer_to(far, 9, via_zenoh=True)
            assert (via_z.action, via_z.reason) == decide(model, far)[:2]
            assert bridge_proc.alive()

            # 2. Firmware Telemetry on ROS, the bridge's own counters, the zenoh mirror.
            lst.wait_for(lambda: lst.messages(ri.TELEMETRY), 10, "firmware telemetry", procs)
            fw_t = lst.messages(ri.TELEMETRY)[-1]
            assert fw_t.frames_received > 0 and fw_t.model_version == 1
            assert fw_t.header.stamp.sec > 1_000_000_000  # restamped with host time
            lst.wait_for(lambda: lst.messages("bridge_node/telemetry"), 5, "bridge telemetry")
            own = lst.messages("bridge_node/telemetry")[-1]
            assert own.frames_received > 20 and own.frames_dropped == 0
            lst.wait_for(lambda: tap.decoded(tap.keys.telemetry, Telemetry), 10, "zenoh telemetry")
            z_actions = tap.decoded(tap.keys.action, Action)
            assert len(z_actions) >= 10
            ros_by_stamp = {(a.header.stamp.sec, a.header.stamp.nanosec): a for a in fw_actions()}
            same = [
                a
                for a in z_actions
                if (a.header.stamp.sec, a.header.stamp.nanosec) in ros_by_stamp
            ]
            assert len(same) >= 10
            assert all(
                a.action == ros_by_stamp[(a.header.stamp.sec, a.header.stamp.nanosec)].action
                for a in same
            )
            lst.wait_for(lambda: lst.messages("bridge_node/hello"), 5, "the latched Hello")
            assert lst.messages("bridge_node/hello")[-1].model_version == 1

            # 3. A model from `navhd export`, over ROS: chunked, swapped, reported, used.
            blob2 = export_blob(untrained_checkpoint, tmp_path / "v2", version=2)
            updates.publish(fixed_update(9, blob2, crc=zlib.crc32(blob2) ^ 1))
            lst.wait_for(
                lambda: "refusing model update v9" in bridge_proc.output,
                10,
                "the corrupt update refused",
                procs,
            )
            updates.publish(fixed_update(2, blob2))
            lst.wait_for(lambda: len(fw_actions(2)) >= 5, 20, "actions of model v2", procs)
            assert any(h.model_version == 2 for h in lst.messages("bridge_node/hello"))
            assert tap.decoded(tap.keys.hello, Hello)[-1].model_version == 2  # (not latched)
            model2 = from_blob(blob2)
            lst.wait_for(lambda: len(with_frames(fw_actions(2))) >= 3, 10, "v2 answers", procs)
            for a, frame in with_frames(fw_actions(2)):
                assert a.action == decide(model2, list(frame.ranges))[0]

            # 4. The same over zenoh: navhd/<robot>/cmd/model_update carries CDR ModelUpdate.
            blob3 = export_blob(untrained_checkpoint, tmp_path / "v3", version=3)
            tap.z.put(tap.keys.cmd_model_update, b"not CDR at all")
            tap.z.put(tap.keys.cmd_model_update, serialize_message(fixed_update(3, blob3)))
            lst.wait_for(lambda: len(fw_actions(3)) >= 5, 20, "actions of model v3", procs)
            assert "not a CDR ModelUpdate" in bridge_proc.output

            # 5. The port vanishes (QEMU killed): logged once, STOP while down.
            logged_before_kill = len(bridge_proc.lines)
            qemu.stop()
            t_kill = time.monotonic()
            lst.wait_for(
                lambda: any(
                    t > t_kill and a.reason == Action.REASON_STALE for t, a in lst.timed(ri.ACTION)
                ),
                5,
                "a fail-safe STOP",
                procs,
            )
            time.sleep(2.0)  # reconnect attempts fail meanwhile
            stops = [a for t, a in lst.timed(ri.ACTION) if t > t_kill]
            assert stops and all(
                a.action == Action.STOP and a.source == Action.SOURCE_FIRMWARE for a in stops
            )
            # once for this loss (a loaded CI machine may have seen a silence earlier: not this)
            after_kill = "\n".join(bridge_proc.lines[logged_before_kill:])
            assert after_kill.count("link down") == 1, after_kill
            assert any(
                a.reason == Action.REASON_STALE for a in tap.decoded(tap.keys.action, Action)
            )

            # 6. The firmware reboots (model v1 from flash): the bridge relinks and re-sends v3.
            t_boot = time.monotonic()
            qemu.start()
            lst.wait_for(
                lambda: any(
                    t > t_boot and a.model_version == 3 and a.reason != Action.REASON_STALE
                    for t, a in lst.timed(ri.ACTION)
                ),
                30,
                "model v3 again after the reboot",
                procs,
            )
            assert "re-sending v3" in bridge_proc.output
            lst.wait_for(
                lambda: lst.messages("bridge_node/telemetry")[-1].watchdog_trips == 1,
                5,
                "one link loss in the bridge telemetry",
                procs,
            )
            tap.z.close()
            # Ctrl-C ends it cleanly: link thread, uploader and zenoh session closed.
            assert bridge_proc.stop() == 0, bridge_proc.output
            assert "Traceback" not in bridge_proc.output
    finally:
        qemu.stop()
