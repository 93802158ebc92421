"""The closed loop with the REAL firmware image under QEMU (mps2-an386, UART0 on a TCP socket):

    sim_node --range_array--> bridge_node (host_driven) --serial--> firmware (QEMU)
    sim_node <----action----- bridge_node <--Action frames-------- firmware
                                   └── zenoh navhd/<robot>/** ──> a zenoh subscriber in this test

sim_node, bridge_node and this test's listener are separate processes talking DDS; the zenoh
subscriber is a real zenoh session connected to the bridge's. Model updates go over ROS and over
zenoh; killing QEMU is the port vanishing, starting it again is a firmware reboot.

Each test starts its own QEMU, sim_node and bridge_node (the `loop` fixture), so one that fails
leaves the others' loops untouched; the image and the exported models are built once.
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Iterator

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.firmware, pytest.mark.slow]

ROBOT = "navhd_test"  # the namespace rosgraph starts nodes in: the bridge's zenoh robot name


def fixed_update(version: int, blob: bytes, crc: int | None = None):
    from navhd_msgs.msg import ModelUpdate

    return ModelUpdate(
        model_version=version,
        format=ModelUpdate.FORMAT_FIXED_POINT,
        data=blob,
        crc32=zlib.crc32(blob) if crc is None else crc,
    )


def stamp_of(msg) -> tuple[int, int]:
    return msg.header.stamp.sec, msg.header.stamp.nanosec


class Loop:
    """One running loop: QEMU, sim_node and bridge_node, this test's listener and zenoh tap."""

    def __init__(self, qemu, procs, lst, tap) -> None:
        from navhd.ros import interface as ri
        from navhd_msgs.msg import (
            Action,
            Hello,
            ModelUpdate,
            RangeArray,
            Telemetry,
            Transition,
        )

        self.qemu, self.procs, self.lst, self.tap = qemu, procs, lst, tap
        self.bridge = procs[1]
        lst.subscribe(RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS)
        lst.subscribe(Action, ri.ACTION, ri.COMMAND_QOS)
        lst.subscribe(Telemetry, ri.TELEMETRY, ri.STATUS_QOS)
        lst.subscribe(Transition, ri.TRANSITION, ri.TRANSITION_QOS)
        lst.subscribe(Telemetry, "bridge_node/telemetry", ri.STATUS_QOS)
        lst.subscribe(Hello, "bridge_node/hello", ri.LATCHED_QOS)
        self.updates = lst.publisher(ModelUpdate, ri.MODEL_UPDATE, ri.LATCHED_QOS)
        self.probe = lst.publisher(RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS)

    def wait_for(self, predicate, timeout: float, what: str):
        return self.lst.wait_for(predicate, timeout, what, self.procs)

    def fw_actions(self, version: int | None = None, after: float = -1.0) -> list:
        """The firmware's own answers (not the bridge's fail-safe STOPs), heard after `after`."""
        from navhd.ros import interface as ri
        from navhd_msgs.msg import Action

        return [
            a
            for t, a in self.lst.timed(ri.ACTION)
            if t > after
            and a.source == Action.SOURCE_FIRMWARE
            and a.reason != Action.REASON_STALE
            and (version is None or a.model_version == version)
        ]

    def stale_stops(self, after: float) -> list:
        from navhd.ros import interface as ri
        from navhd_msgs.msg import Action

        return [a for t, a in self.lst.timed(ri.ACTION)
                if t > after and a.reason == Action.REASON_STALE]

    def with_frames(self, actions) -> list:
        """(action, the sim frame it answers) for the actions whose frame the listener heard
        (the sensor topic is best effort: it may miss one, or join late)."""
        from navhd.ros import interface as ri

        frames = {stamp_of(f): f for f in self.lst.messages(ri.RANGE_ARRAY)}
        return [(a, frames[stamp_of(a)]) for a in actions if stamp_of(a) in frames]

    def answer_to(self, ranges, sec: int, via_zenoh: bool = False):
        """The firmware's answer to a frame this test sends (resent until answered)."""
        from waiting import resend_until

        from navhd_msgs.msg import RangeArray

        frame = RangeArray(layout_version=1, ranges=ranges)
        frame.header.stamp.sec = sec

        def send() -> None:
            if via_zenoh:
                self.tap.put(self.tap.keys.cmd_range_array, frame)
            else:
                self.probe.publish(frame)

        def answered() -> list:
            return [a for a in self.fw_actions() if a.header.stamp.sec == sec]

        return resend_until(send, answered, 30, f"the answer to {ranges}", self.procs,
                            period=0.2)[0]

    def update_over_ros(self, version: int, blob: bytes) -> None:
        """Publish a model and wait until the firmware answers with it."""
        self.updates.publish(fixed_update(version, blob))
        self.wait_for(lambda: len(self.fw_actions(version)) >= 5, 20,
                      f"actions of model v{version}")


@pytest.fixture
def loop(firmware_image) -> Iterator[Loop]:
    """A fresh loop, running: 20 firmware actions answering the sim's frames were heard."""
    from qemu_board import Qemu, free_port
    from rosgraph import listener, nodes
    from zenoh_tap import ZenohTap

    zport = free_port()
    qemu = Qemu(firmware_image).start()
    bridge = {
        "port": qemu.url,
        "mode": "host_driven",
        "num_sensors": 8,
        "silence_timeout": 1.5,
        "reconnect_max": 0.5,
        "zenoh_mode": "peer",
        "zenoh_listen": [f"tcp/127.0.0.1:{zport}"],
        "zenoh_multicast_scouting": False,
        # These tests push unsigned updates (tests/test_bridge_security.py: signed ones).
        "allow_unsigned_models": True,
    }
    sim = {"seed": 3, "time_scale": 2.0, "per_sensor_topics": False, "action_timeout": 1.0}
    try:
        with (
            nodes(("navhd_sim", "sim_node", sim), ("navhd", "bridge_node", bridge)) as procs,
            listener() as lst,
        ):
            tap = ZenohTap(f"tcp/127.0.0.1:{zport}", ROBOT)
            try:
                running = Loop(qemu, procs, lst, tap)
                running.wait_for(
                    lambda: (len(running.with_frames(running.fw_actions())) >= 20
                             and tap.samples),  # the zenoh session is up both ways
                    120,  # ~3 s idle; over 40 s once, on 2 cores beside a training grid
                    "20 firmware actions answering the sim's frames, zenoh samples",
                )
                yield running
            finally:
                tap.close()
    finally:
        qemu.stop()


def test_firmware_answers_the_sims_frames_as_the_reference_decides(loop):
    from qemu_board import shipped_blob

    from navhd.export.fixed_point import decide, from_blob

    model = from_blob(shipped_blob())
    answered = loop.with_frames(loop.fw_actions())
    assert len(answered) >= 20
    for a, frame in answered:
        want_action, want_reason, want_scores = decide(model, list(frame.ranges))
        assert (a.action, a.reason) == (want_action, want_reason)
        np.testing.assert_array_equal(np.asarray(a.scores, np.float32), want_scores)
        assert a.model_version == model.version == 1


def test_the_sim_steps_with_the_firmwares_actions(loop):
    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action

    # Only steps after the listener heard the first firmware Action: earlier ones it missed.
    t_first = min(t for t, a in loop.lst.timed(ri.ACTION) if a.source == Action.SOURCE_FIRMWARE)

    def moving() -> list[int]:
        return [t.action for when, t in loop.lst.timed(ri.TRANSITION)
                if when > t_first + 0.3 and t.action != Action.STOP]

    loop.wait_for(lambda: len(moving()) >= 5, 20, "5 sim steps that moved the robot")
    sent = {a.action for a in loop.fw_actions()}
    assert set(moving()) <= sent, (moving(), sent)


def test_bad_frames_get_the_firmwares_fail_safe_answer(loop):
    """Bad frames reach the firmware as they are, and it answers them with a STOP."""
    from navhd_msgs.msg import Action

    nan = float("nan")
    short = loop.answer_to([1.0] * 5, 7)
    assert (short.action, short.reason) == (Action.STOP, Action.REASON_MALFORMED)
    unknown = loop.answer_to([nan, nan, nan] + [1.0] * 5, 8)
    assert (unknown.action, unknown.reason) == (Action.STOP, Action.REASON_UNKNOWN)
    assert loop.bridge.alive()


def test_a_frame_from_zenoh_is_answered_like_one_from_ros(loop):
    from qemu_board import shipped_blob

    from navhd.export.fixed_point import decide, from_blob

    far = [float("inf")] * 4 + [3.0] * 4
    via_z = loop.answer_to(far, 9, via_zenoh=True)
    assert (via_z.action, via_z.reason) == decide(from_blob(shipped_blob()), far)[:2]


def test_firmware_and_bridge_report_on_ros(loop):
    """The firmware's Telemetry (restamped), the bridge's own counters, the latched Hello."""
    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, Telemetry

    loop.wait_for(lambda: loop.lst.messages(ri.TELEMETRY), 10, "firmware telemetry")
    fw_t = loop.lst.messages(ri.TELEMETRY)[-1]
    assert fw_t.frames_received > 0 and fw_t.model_version == 1
    assert fw_t.header.stamp.sec > 1_000_000_000  # restamped with host time
    loop.wait_for(
        lambda: [t for t in loop.lst.messages("bridge_node/telemetry") if t.frames_received > 20],
        10,
        "bridge telemetry counting more than 20 frames",
    )
    own = loop.lst.messages("bridge_node/telemetry")[-1]
    assert own.frames_dropped == 0
    # The bridge's stop_reason is sticky (why it last stopped the motors): NONE unless it ever
    # sent a fail-safe STOP, which it does only for a connection that failed (on a loaded
    # machine the firmware's first Hello can miss the 2 s handshake) or went down.
    stopped = "fail-safe STOP" in loop.bridge.output
    assert own.stop_reason == (Action.REASON_STALE if stopped
                               else Telemetry.STOP_REASON_NONE), loop.bridge.output[-2000:]
    assert fw_t.host_action_timeouts == 0 and fw_t.malformed_actions == 0  # drive onboard
    loop.wait_for(lambda: loop.lst.messages("bridge_node/hello"), 5, "the latched Hello")
    assert loop.lst.messages("bridge_node/hello")[-1].model_version == 1


def test_zenoh_mirrors_the_actions_and_telemetry(loop):
    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, Telemetry

    tap = loop.tap
    loop.wait_for(lambda: tap.decoded(tap.keys.telemetry, Telemetry), 10, "zenoh telemetry")

    def mirrored() -> list:
        ros_by_stamp = {stamp_of(a): a for a in loop.fw_actions()}
        return [(z, ros_by_stamp[stamp_of(z)])
                for z in tap.decoded(tap.keys.action, Action) if stamp_of(z) in ros_by_stamp]

    loop.wait_for(lambda: len(mirrored()) >= 10, 10, "10 actions both on zenoh and ROS")
    assert all(z.action == a.action for z, a in mirrored())
    # the Telemetry mirrored whole, the fail-safe fields too
    fail_safe = ("watchdog_trips", "host_action_timeouts", "malformed_actions", "stop_reason")
    ros_by_stamp = {stamp_of(t): t for t in loop.lst.messages(ri.TELEMETRY)}
    pairs = [(z, ros_by_stamp[stamp_of(z)]) for z in tap.decoded(tap.keys.telemetry, Telemetry)
             if stamp_of(z) in ros_by_stamp]
    assert pairs, "no zenoh Telemetry the ROS listener heard too"
    assert all(getattr(z, f) == getattr(r, f) for z, r in pairs for f in fail_safe)


def test_a_model_update_over_ros_is_checked_sent_and_used(loop, exported):
    from navhd.export.fixed_point import decide, from_blob
    from navhd_msgs.msg import Hello

    blob2 = exported(2)
    loop.updates.publish(fixed_update(9, blob2, crc=zlib.crc32(blob2) ^ 1))
    loop.wait_for(lambda: "refusing model update v9" in loop.bridge.output, 10,
                  "the corrupt update refused")
    loop.update_over_ros(2, blob2)
    hellos = loop.lst.messages
    loop.wait_for(lambda: any(h.model_version == 2 for h in hellos("bridge_node/hello")), 5,
                  "the Hello of model v2 on ROS")
    tap = loop.tap
    loop.wait_for(lambda: any(h.model_version == 2 for h in tap.decoded(tap.keys.hello, Hello)),
                  5, "the Hello of model v2 on zenoh")
    model2 = from_blob(blob2)
    loop.wait_for(lambda: len(loop.with_frames(loop.fw_actions(2))) >= 3, 10, "v2 answers")
    for a, frame in loop.with_frames(loop.fw_actions(2)):
        assert a.action == decide(model2, list(frame.ranges))[0]


def test_a_model_update_over_zenoh_is_checked_and_used(loop, exported):
    """navhd/<robot>/cmd/model_update carries a CDR ModelUpdate."""
    from waiting import resend_until

    tap = loop.tap
    resend_until(lambda: tap.z.put(tap.keys.cmd_model_update, b"not CDR at all"),
                 lambda: "not a CDR ModelUpdate" in loop.bridge.output, 10,
                 "the bytes that are not CDR refused", loop.procs, period=0.5)
    tap.put(tap.keys.cmd_model_update, fixed_update(3, exported(3)))
    loop.wait_for(lambda: len(loop.fw_actions(3)) >= 5, 20, "actions of model v3")


def test_losing_the_port_fails_safe_and_is_logged_once(loop):
    """QEMU killed: STOP (source firmware, reason stale) while down, on ROS and zenoh; one log
    line for the outage however many reconnect attempts fail."""
    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action

    logged_before_kill = len(loop.bridge.lines)
    loop.qemu.stop()
    t_kill = time.monotonic()
    # The bridge's STOPs come every 0.5 s while down: 4 of them span ~2 s, several reconnect
    # attempts (reconnect_max 0.5 s).
    loop.wait_for(lambda: len(loop.stale_stops(t_kill)) >= 4, 10, "4 fail-safe STOPs")
    stops = [a for t, a in loop.lst.timed(ri.ACTION) if t > t_kill]
    assert all(a.action == Action.STOP and a.source == Action.SOURCE_FIRMWARE for a in stops)
    # once for this loss (a loaded CI machine may have seen a silence earlier: not this)
    after_kill = "\n".join(loop.bridge.lines[logged_before_kill:])
    assert after_kill.count("link down") == 1, after_kill
    tap = loop.tap
    loop.wait_for(
        lambda: any(a.reason == Action.REASON_STALE for a in tap.decoded(tap.keys.action, Action)),
        5,
        "a fail-safe STOP on zenoh",
    )


def test_a_rebooted_firmware_gets_the_last_model_again(loop, exported):
    """The firmware reboots with model v1 from flash: the bridge relinks and re-sends v2."""
    loop.update_over_ros(2, exported(2))
    # a slow QEMU boot on a loaded machine can already have cost a (silent) link loss: count
    # from here
    before = loop.wait_for(lambda: loop.lst.messages("bridge_node/telemetry")[-1:], 10,
                           "bridge telemetry")[0].watchdog_trips
    loop.qemu.stop()
    t_kill = time.monotonic()
    loop.wait_for(lambda: loop.stale_stops(t_kill), 5, "a fail-safe STOP")
    t_boot = time.monotonic()
    loop.qemu.start()
    loop.wait_for(lambda: loop.fw_actions(2, after=t_boot), 30, "model v2 again after the reboot")
    assert "re-sending v2" in loop.bridge.output
    loop.wait_for(
        lambda: [t for t in loop.lst.messages("bridge_node/telemetry")[-1:]
                 if t.watchdog_trips > before],
        5,
        "the link loss counted in the bridge telemetry",
    )


def test_ctrl_c_stops_the_bridge_cleanly(loop, exported):
    """After an upload: link thread, uploader and zenoh session all end on SIGINT."""
    loop.update_over_ros(2, exported(2))
    loop.tap.close()
    assert loop.bridge.stop() == 0, loop.bridge.output
    assert "Traceback" not in loop.bridge.output
