"""One filled-in instance of every navhd_msgs type (and sensor_msgs/Range), for round-trip tests.

Every field gets a value other than its default, so a field dropped or mangled on the way shows up.
"""

from __future__ import annotations

import importlib
import math
import zlib


def sample_messages() -> dict[str, object]:
    """Full type name -> an rclpy message instance."""
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import Range
    from std_msgs.msg import Header

    from navhd_msgs.msg import (
        Action,
        AdaptCommand,
        AdaptReply,
        AdaptRequest,
        DriveMode,
        Hello,
        ModelChunk,
        ModelUpdate,
        RangeArray,
        SensorInfo,
        SensorLayout,
        Telemetry,
        Transition,
    )

    header = Header(stamp=Time(sec=1765500000, nanosec=123456789), frame_id="base_link")
    info = [
        SensorInfo(
            frame_id=f"sonar_{i}",
            x=0.05 * i,
            y=-0.02 * i,
            yaw=0.785 * i,
            field_of_view=0.52,
            min_range=0.15,
            max_range=6.45,
        )
        for i in range(3)
    ]
    blob = bytes(range(256)) * 3
    # every field away from its default, the answer fields included
    adapt = AdaptCommand(command=AdaptCommand.IMITATION | AdaptCommand.REINFORCE, rate=64,
                         max_step=AdaptCommand.MAX_STEP, close_mm=250, rollback_below=-12800,
                         updates=1000, refused=2, frames=1500, reward_avg=-300, rolled_back=1)
    return {
        "sensor_msgs/msg/Range": Range(
            header=header,
            radiation_type=Range.ULTRASOUND,
            field_of_view=0.52,
            min_range=0.15,
            max_range=6.45,
            range=1.25,
            variance=0.0004,
        ),
        "navhd_msgs/msg/SensorInfo": info[1],
        "navhd_msgs/msg/SensorLayout": SensorLayout(header=header, version=7, sensors=info),
        "navhd_msgs/msg/RangeArray": RangeArray(
            header=header, layout_version=7, ranges=[0.5, math.inf, -math.inf, 6.0]
        ),
        "navhd_msgs/msg/Action": Action(
            header=header,
            action=Action.FORWARD_RIGHT,
            scores=[0.1, -0.2, 0.3, 0.9],
            model_version=42,
            source=Action.SOURCE_FIRMWARE,
            reason=Action.REASON_EXPLORE,
        ),
        "navhd_msgs/msg/Transition": Transition(
            header=header,
            state=[0.1, 0.2, 0.3],
            action=Action.FORWARD,
            reward=-99.0,
            next_state=[0.4, 0.5, 0.6],
            terminated=True,
            truncated=False,
            episode=3,
            step=17,
        ),
        "navhd_msgs/msg/ModelUpdate": ModelUpdate(
            header=header,
            model_version=5,
            format=ModelUpdate.FORMAT_FIXED_POINT,
            data=blob,
            crc32=zlib.crc32(blob),
        ),
        "navhd_msgs/msg/ModelChunk": ModelChunk(
            model_version=5,
            total_size=len(blob),
            offset=192,
            crc32=zlib.crc32(blob),
            data=blob[192:384],
        ),
        "navhd_msgs/msg/Telemetry": Telemetry(
            header=header,
            uptime_ms=123456,
            loop_period=0.2,
            inference_instructions=5800,
            inference_cycles=7200,
            frames_received=1000,
            frames_dropped=3,
            crc_errors=2,
            watchdog_trips=1,
            model_version=5,
            host_action_timeouts=1,
            malformed_actions=2,
            stop_reason=Action.REASON_MALFORMED,
        ),
        "navhd_msgs/msg/Hello": Hello(
            protocol_version=Hello.PROTOCOL_VERSION,
            firmware_version=0x000100,
            model_version=5,
            num_sensors=8,
            num_actions=Action.NUM_ACTIONS,
        ),
        "navhd_msgs/msg/DriveMode": DriveMode(mode=DriveMode.HOST),
        "navhd_msgs/msg/AdaptCommand": adapt,
        "navhd_msgs/msg/AdaptRequest": AdaptRequest(
            sequence=1765500001, command=adapt, key_id="0123456789abcdef",
            signature=bytes(range(64))),
        "navhd_msgs/msg/AdaptReply": AdaptReply(
            header=header, sequence=1765500001, refused="", state=adapt,
            model=ModelUpdate(header=header, model_version=5,
                              format=ModelUpdate.FORMAT_FIXED_POINT, data=blob,
                              crc32=zlib.crc32(blob))),
    }


def message_class(type_name: str):
    """'pkg/msg/Name' -> the rclpy message class."""
    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def topic_for(type_name: str) -> str:
    return "/navhd_test/" + type_name.replace("/msg/", "_").lower()
