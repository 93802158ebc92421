"""The drive modes with the REAL firmware image under QEMU (mps2-an386, UART0 on a TCP socket).

ONBOARD (the boot default): the firmware's model drives; host Actions are refused (counted in
its Telemetry's frames_dropped) and never arm the motors. HOST (a DriveMode frame): host Actions
drive, each for DriveMode.HOST_TIMEOUT_MS; silence stops the motors and the firmware says so
with its own STOP (reason STALE) and in its Telemetry (stop_reason STALE, a watchdog trip and a
host_action_timeouts); a malformed Action stops them at once (reason MALFORMED, and Telemetry's
stop_reason MALFORMED and malformed_actions). QEMU's board has no motors to look at, so "the
motors stopped" is read where the firmware reports it: its STOP frames and its Telemetry.

The first tests talk to the firmware directly (navhd.wire.link.FrameLink); the last runs
bridge_node with drive:=host between a host "policy" (this test's publisher) and the firmware.
"No STOP while the host keeps talking" is checked over a bounded window (three timeouts long):
an absence can only be watched for a while.
"""

from __future__ import annotations

import math
import struct
import threading
import time
import zlib
from collections.abc import Iterator

import pytest

pytestmark = [pytest.mark.firmware, pytest.mark.slow]

TIMEOUT_S = 0.5  # DriveMode.HOST_TIMEOUT_MS, the firmware's watchdog
NAN4 = [math.nan] * 4


@pytest.fixture(scope="module")
def firmware_image():
    from qemu_board import qemu_image

    return qemu_image()


@pytest.fixture
def qemu(firmware_image) -> Iterator:
    from qemu_board import Qemu

    with Qemu(firmware_image) as q:
        yield q


@pytest.fixture
def link(qemu) -> Iterator:
    from navhd import wire
    from navhd.wire.link import FrameLink

    lnk = FrameLink.tcp("127.0.0.1", qemu.port)
    try:
        lnk.expect(wire.Hello.TYPE_ID, timeout=10.0)  # the boot Hello (QEMU waits for us)
        yield lnk
    finally:
        lnk.close()


def host_action(action: int, source: int | None = None):
    from navhd import wire

    return wire.Action(header=wire.Stamp(7, 0), action=action, scores=list(NAN4),
                       model_version=0,
                       source=wire.Action.SOURCE_POLICY if source is None else source,
                       reason=wire.Action.REASON_GREEDY)


def frames_within(link, seconds: float, msg_type: int) -> list:
    """Every frame of `msg_type` that arrives within `seconds` (a bounded window)."""
    deadline, out = time.monotonic() + seconds, []
    while (left := deadline - time.monotonic()) > 0:
        frame = link.recv(left)
        if frame is not None and frame.msg_type == msg_type:
            out.append(frame.fields)
    return out


def telemetry_where(link, predicate, timeout: float = 5.0):
    """The first Telemetry (sent once a second; slack for a starved QEMU on a loaded machine)
    for which `predicate` holds."""
    from navhd import wire

    deadline = time.monotonic() + timeout
    seen = []
    while time.monotonic() < deadline:
        t = link.expect(wire.Telemetry.TYPE_ID, max(0.0, deadline - time.monotonic())).fields
        if predicate(t):
            return t
        seen.append(t)
    raise AssertionError(f"no such Telemetry within {timeout} s; saw {seen}")


def drive_until_telemetry(link, min_actions: int, timeout: float = 10.0) -> tuple[list, list]:
    """Host Actions at 10 Hz until `min_actions` were sent and a Telemetry came back meanwhile:
    (the firmware's Actions, its Telemetry) received while the host kept talking."""
    from navhd import wire

    deadline, sent, actions, telemetry = time.monotonic() + timeout, 0, [], []
    while sent < min_actions or not telemetry:
        assert time.monotonic() < deadline, f"{sent} Actions sent, {len(telemetry)} Telemetry"
        link.send(host_action(wire.Action.FORWARD))
        sent += 1
        tick = time.monotonic() + 0.1
        while (left := tick - time.monotonic()) > 0:
            frame = link.recv(left)
            if frame is not None and frame.msg_type == wire.Action.TYPE_ID:
                actions.append(frame.fields)
            elif frame is not None and frame.msg_type == wire.Telemetry.TYPE_ID:
                telemetry.append(frame.fields)
    return actions, telemetry


def set_mode(link, mode: int) -> None:
    from navhd import wire

    link.send(wire.DriveMode(mode=mode))
    answer = link.expect(wire.DriveMode.TYPE_ID, timeout=2.0).fields
    assert answer.mode == mode


def model_answers(link) -> object:
    """Send a sensor frame; the firmware's model answers it with a greedy Action."""
    from navhd import wire

    link.send(wire.RangeArray(header=wire.Stamp(3, 0), layout_version=0, ranges=[2.0] * 8))
    return link.expect(wire.Action.TYPE_ID, timeout=2.0).fields


def test_onboard_mode_ignores_host_actions(link):
    from navhd import wire

    for _ in range(5):
        link.send(host_action(wire.Action.FORWARD))
    # Nothing obeyed, so nothing to stop: no Action from the firmware at all.
    assert frames_within(link, 3 * TIMEOUT_S, wire.Action.TYPE_ID) == []
    t = telemetry_where(link, lambda t: t.frames_dropped >= 5)
    assert t.watchdog_trips == 0
    # refused unread, not judged: no fail-safe stop, nothing malformed
    assert t.stop_reason == wire.Telemetry.STOP_REASON_NONE
    assert t.malformed_actions == 0 and t.host_action_timeouts == 0
    answer = model_answers(link)
    assert answer.source == wire.Action.SOURCE_FIRMWARE
    assert answer.reason == wire.Action.REASON_GREEDY
    assert answer.model_version == 1  # the linked-in model


def test_host_mode_obeys_fresh_actions_and_stops_on_silence(link):
    from navhd import wire

    set_mode(link, wire.DriveMode.HOST)
    # The host drives at 10 Hz for three timeouts (and until a Telemetry came): no fail-safe
    # STOP meanwhile, and the Telemetry says so.
    stops, before = drive_until_telemetry(link, 15)
    fell_silent = time.monotonic()
    assert stops == []
    assert all(t.stop_reason == wire.Telemetry.STOP_REASON_NONE and t.host_action_timeouts == 0
               and t.watchdog_trips == 0 for t in before), before
    stop = link.expect(wire.Action.TYPE_ID, timeout=5.0).fields
    waited = time.monotonic() - fell_silent
    assert stop.action == wire.Action.STOP
    assert stop.reason == wire.Action.REASON_STALE
    assert stop.source == wire.Action.SOURCE_FIRMWARE
    assert stop.model_version == 0 and all(math.isnan(s) for s in stop.scores)
    assert TIMEOUT_S - 0.15 <= waited <= TIMEOUT_S + 1.5, waited
    t = telemetry_where(link, lambda t: t.watchdog_trips == 1)
    assert t.stop_reason == wire.Action.REASON_STALE  # why: the host fell silent
    assert t.host_action_timeouts == 1 and t.malformed_actions == 0
    # One STOP per silence, not one per poll.
    assert frames_within(link, 2 * TIMEOUT_S, wire.Action.TYPE_ID) == []


def test_host_mode_malformed_action_stops_at_once(link):
    from navhd import wire

    set_mode(link, wire.DriveMode.HOST)
    for bad in (host_action(wire.Action.NUM_ACTIONS),  # no such action
                host_action(wire.Action.FORWARD, wire.Action.SOURCE_FIRMWARE)):  # not the host's
        link.send(host_action(wire.Action.FORWARD))
        sent = time.monotonic()
        link.send(bad)
        stop = link.expect(wire.Action.TYPE_ID, timeout=2.0).fields
        assert stop.reason == wire.Action.REASON_MALFORMED, stop
        assert stop.action == wire.Action.STOP
        assert time.monotonic() - sent < TIMEOUT_S  # at once, not by the watchdog
    t = telemetry_where(link, lambda t: t.malformed_actions == 2)
    assert t.stop_reason == wire.Action.REASON_MALFORMED
    assert t.host_action_timeouts == 0 and t.watchdog_trips == 0
    # An Action frame whose payload does not decode is no Action: dropped and counted, and
    # the motors it leaves running stop by the watchdog.
    link.send(host_action(wire.Action.FORWARD))
    payload = host_action(wire.Action.FORWARD).encode()[:-1]  # a valid CRC, a short payload
    body = struct.pack("<BBH", wire.Action.TYPE_ID, 200, len(payload)) + payload
    link.send_raw(wire.cobs_encode(body + struct.pack("<I", zlib.crc32(body))) + b"\x00")
    stop = link.expect(wire.Action.TYPE_ID, timeout=3.0).fields
    assert stop.reason == wire.Action.REASON_STALE
    t = telemetry_where(link, lambda t: t.watchdog_trips == 1)
    assert t.frames_dropped >= 3  # two refused Actions and the undecodable one
    # the latest stop was the watchdog's; an undecodable frame is no malformed Action
    assert t.stop_reason == wire.Action.REASON_STALE
    assert t.host_action_timeouts == 1 and t.malformed_actions == 2


def test_host_mode_round_trip_back_to_the_model(link):
    from navhd import wire

    set_mode(link, wire.DriveMode.HOST)
    link.send(wire.RangeArray(header=wire.Stamp(3, 0), layout_version=0, ranges=[2.0] * 8))
    assert frames_within(link, 2 * TIMEOUT_S, wire.Action.TYPE_ID) == []  # the model is off
    link.send(wire.DriveMode(mode=9))  # no such mode: refused, the answer names the one kept
    assert link.expect(wire.DriveMode.TYPE_ID, timeout=2.0).fields.mode == wire.DriveMode.HOST
    set_mode(link, wire.DriveMode.ONBOARD)
    assert model_answers(link).reason == wire.Action.REASON_GREEDY


@pytest.mark.ros
def test_bridge_forwards_host_actions_in_host_mode(qemu):
    from rosgraph import listener, nodes

    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, Telemetry

    bridge = {"port": qemu.url, "drive": "host", "zenoh_mode": "off", "silence_timeout": 5.0}
    with nodes(("navhd", "bridge_node", bridge)) as procs, listener() as lst:
        (proc,) = procs
        lst.subscribe(Action, ri.ACTION, ri.COMMAND_QOS)
        lst.subscribe(Telemetry, ri.TELEMETRY, ri.STATUS_QOS)
        pub = lst.publisher(Action, ri.ACTION, ri.COMMAND_QOS)
        lst.wait_for(lambda: "the firmware runs drive mode host" in proc.output, 30,
                     "the firmware in host drive mode", procs)

        def firmware_stops() -> list:
            return [a for a in lst.messages(ri.ACTION)
                    if a.source == Action.SOURCE_FIRMWARE and a.model_version == 0]

        stop_driving = threading.Event()

        def teleop() -> None:  # what teleop_node sends: SOURCE_TELEOP, REASON_COMMANDED, 10 Hz
            while not stop_driving.wait(0.1):
                pub.publish(Action(action=Action.FORWARD, scores=NAN4, model_version=0,
                                   source=Action.SOURCE_TELEOP, reason=Action.REASON_COMMANDED))

        def received() -> list[int]:  # the firmware's count of valid frames, each report
            return [t.frames_received for t in lst.messages(ri.TELEMETRY)]

        before = lst.wait_for(received, 5, "the firmware's first telemetry", procs)[-1]
        driver = threading.Thread(target=teleop, daemon=True)
        driver.start()
        try:
            # Until the firmware has had 10 of them: the bridge's subscription may match this
            # publisher only seconds after it starts (DDS discovery on a loaded machine), and
            # what is published before is lost.
            lst.wait_for(lambda: len([a for a in lst.messages(ri.ACTION)
                                      if a.source == Action.SOURCE_TELEOP]) >= 15
                         and max(received()) >= before + 10, 20,
                         "15 teleop Actions, 10 of them received by the firmware", procs)
            assert firmware_stops() == []  # forwarded and fresh: no fail-safe STOP
        finally:
            stop_driving.set()
            driver.join(2)
        stop = lst.wait_for(lambda: firmware_stops(), 5, "the firmware's STOP", procs)[0]
        assert stop.reason == Action.REASON_STALE and stop.action == Action.STOP
        told = lst.wait_for(lambda: [t for t in lst.messages(ri.TELEMETRY)
                                     if t.watchdog_trips >= 1], 5,
                            "a watchdog trip in the firmware's telemetry", procs)[0]
        # the ROS Telemetry says why, as the firmware's does
        assert told.stop_reason == Action.REASON_STALE
        assert told.host_action_timeouts == told.watchdog_trips and told.malformed_actions == 0
        assert "link down" not in proc.output  # the firmware stopped, the link stayed up
