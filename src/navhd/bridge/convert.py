"""Wire dataclasses (navhd.wire) <-> navhd_msgs messages. Needs the navhd_msgs Python types, not
a running rclpy: a message is built and read like any object."""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from sensor_msgs.msg import Range

from navhd import wire
from navhd_msgs import msg as ros

# uint32 fields of Telemetry; the firmware sends exact values, the bridge's own may overflow.
_U32 = 0xFFFFFFFF


def to_time(stamp: wire.Stamp) -> Time:
    return Time(sec=int(stamp.sec), nanosec=int(stamp.nanosec))


def from_time(t: Time) -> wire.Stamp:
    return wire.Stamp(int(t.sec), int(t.nanosec))


def range_array_to_ros(m: wire.RangeArray, frame_id: str) -> ros.RangeArray:
    out = ros.RangeArray(layout_version=m.layout_version, ranges=[float(r) for r in m.ranges])
    out.header.stamp, out.header.frame_id = to_time(m.header), frame_id
    return out


def range_array_from_ros(m: ros.RangeArray) -> wire.RangeArray:
    return wire.RangeArray(
        header=from_time(m.header.stamp),
        layout_version=int(m.layout_version),
        ranges=[float(r) for r in m.ranges],
    )


def action_to_ros(m: wire.Action, frame_id: str) -> ros.Action:
    out = ros.Action(
        action=m.action,
        scores=[float(s) for s in m.scores],
        model_version=m.model_version,
        source=m.source,
        reason=m.reason,
    )
    out.header.stamp, out.header.frame_id = to_time(m.header), frame_id
    return out


def action_from_ros(m: ros.Action) -> wire.Action:
    """A host Action for the firmware (host drive mode); the firmware judges its fields."""
    return wire.Action(
        header=from_time(m.header.stamp),
        action=int(m.action),
        scores=[float(s) for s in m.scores],
        model_version=int(m.model_version),
        source=int(m.source),
        reason=int(m.reason),
    )


def telemetry_to_ros(m: wire.Telemetry, frame_id: str) -> ros.Telemetry:
    out = ros.Telemetry(
        uptime_ms=m.uptime_ms,
        loop_period=float(m.loop_period),
        inference_instructions=m.inference_instructions,
        inference_cycles=m.inference_cycles,
        frames_received=m.frames_received,
        frames_dropped=m.frames_dropped,
        crc_errors=m.crc_errors,
        watchdog_trips=m.watchdog_trips,
        model_version=m.model_version,
        host_action_timeouts=m.host_action_timeouts,
        malformed_actions=m.malformed_actions,
        stop_reason=m.stop_reason,
    )
    out.header.stamp, out.header.frame_id = to_time(m.header), frame_id
    return out


def hello_to_ros(m: wire.Hello) -> ros.Hello:
    return ros.Hello(
        protocol_version=m.protocol_version,
        firmware_version=m.firmware_version,
        model_version=m.model_version,
        num_sensors=m.num_sensors,
        num_actions=m.num_actions,
    )


def stop_action(stamp: Time, model_version: int, frame_id: str) -> ros.Action:
    """The bridge's fail-safe STOP for a lost link (see docs/BRIDGE.md: why SOURCE_FIRMWARE)."""
    out = ros.Action(
        action=ros.Action.STOP,
        scores=[math.nan] * ros.Action.NUM_ACTIONS,
        model_version=model_version,
        source=ros.Action.SOURCE_FIRMWARE,
        reason=ros.Action.REASON_STALE,
    )
    out.header.stamp, out.header.frame_id = stamp, frame_id
    return out


def per_sensor_ranges(m: ros.RangeArray, sensors) -> list[Range]:
    """sensor_msgs/Range per sensor, from a RangeArray and the layout's SensorInfo-like specs
    (frame_id, fov, min_range, max_range); REP 117 values pass through unchanged."""
    out = []
    for s, r in zip(sensors, m.ranges, strict=True):
        msg = Range(
            radiation_type=Range.ULTRASOUND,
            field_of_view=float(s.fov),
            min_range=float(s.min_range),
            max_range=float(s.max_range),
            range=float(r),
        )
        msg.header.stamp, msg.header.frame_id = m.header.stamp, s.frame_id
        out.append(msg)
    return out


def clamp_u32(x: int) -> int:
    return min(max(int(x), 0), _U32)
