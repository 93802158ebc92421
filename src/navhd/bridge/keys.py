"""The zenoh key space of one robot's bridge, named once (docs/BRIDGE.md has the table).

Every key sits under `navhd/<robot>/`; every payload is the CDR serialization of the ROS message
named in the table (rclpy.serialization.serialize_message), so any zenoh peer with the navhd_msgs
type support, or rosbags' CDR reader, decodes it the way a ROS subscriber would.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

ROOT = "navhd"
# A zenoh key chunk may not hold wildcards or the verbatim/selector characters, and must not be
# empty; a robot name is one chunk.
_ROBOT_NAME = re.compile(r"^[A-Za-z0-9_\-.]+$")


def robot_from_namespace(namespace: str, default: str = "microbot") -> str:
    """The robot's name from a ROS namespace: '/microbot' -> 'microbot', '/a/b' -> 'a_b'."""
    name = namespace.strip("/").replace("/", "_")
    return name or default


@dataclass(frozen=True)
class KeySpace:
    """Keys of one robot. `robot` must be a single zenoh key chunk (letters, digits, _ - .)."""

    robot: str

    def __post_init__(self) -> None:
        if not _ROBOT_NAME.match(self.robot):
            raise ValueError(
                f"robot name {self.robot!r} is not one zenoh key chunk "
                "(use letters, digits, _ - .)"
            )

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.robot}"

    # firmware -> everyone (mirrored)
    @property
    def range_array(self) -> str:
        return f"{self.prefix}/range_array"

    @property
    def action(self) -> str:
        return f"{self.prefix}/action"

    @property
    def telemetry(self) -> str:
        return f"{self.prefix}/telemetry"

    @property
    def hello(self) -> str:
        return f"{self.prefix}/hello"

    @property
    def bridge_telemetry(self) -> str:
        return f"{self.prefix}/bridge/telemetry"

    @property
    def adapt_reply(self) -> str:
        return f"{self.prefix}/bridge/adapt_reply"

    # everyone -> firmware (commands)
    @property
    def cmd_model_update(self) -> str:
        return f"{self.prefix}/cmd/model_update"

    @property
    def cmd_range_array(self) -> str:
        return f"{self.prefix}/cmd/range_array"

    @property
    def cmd_adapt(self) -> str:
        return f"{self.prefix}/cmd/adapt"

    @property
    def all(self) -> str:
        """Wildcard for everything of this robot (a monitoring subscriber)."""
        return f"{self.prefix}/**"
