"""The robot's action set: the four motion primitives, and why an Action was chosen.

One source: navhd_msgs/msg/Action.msg. The constants here are read from the serial-link
codec that `navhd.wire.msggen` generates from that same .msg file (a test keeps the generated
file in step with the .msg), so the simulator, the learners, the nodes, the exporter and the
firmware cannot disagree on what action 2 is. Importing this module needs neither rclpy nor
the simulator.
"""

from __future__ import annotations

from navhd.wire.messages import Action as _Action
from navhd.wire.messages import Telemetry as _Telemetry

STOP: int = _Action.STOP
FORWARD: int = _Action.FORWARD
FORWARD_LEFT: int = _Action.FORWARD_LEFT
FORWARD_RIGHT: int = _Action.FORWARD_RIGHT
NUM_ACTIONS: int = _Action.NUM_ACTIONS

# Index = action id: ACTION_NAMES[FORWARD_LEFT] == "FORWARD_LEFT".
ACTION_NAMES: tuple[str, ...] = tuple(sorted(
    ("STOP", "FORWARD", "FORWARD_LEFT", "FORWARD_RIGHT"), key=lambda name: getattr(_Action, name)
))

SOURCE_POLICY: int = _Action.SOURCE_POLICY
SOURCE_FIRMWARE: int = _Action.SOURCE_FIRMWARE
SOURCE_TELEOP: int = _Action.SOURCE_TELEOP
SOURCE_DEMONSTRATOR: int = _Action.SOURCE_DEMONSTRATOR

REASON_GREEDY: int = _Action.REASON_GREEDY
REASON_EXPLORE: int = _Action.REASON_EXPLORE
REASON_STALE: int = _Action.REASON_STALE
REASON_MALFORMED: int = _Action.REASON_MALFORMED
REASON_UNKNOWN: int = _Action.REASON_UNKNOWN
REASON_COMMANDED: int = _Action.REASON_COMMANDED

# Telemetry.stop_reason: why the firmware last stopped the motors by itself (an Action reason).
STOP_REASON_NONE: int = _Telemetry.STOP_REASON_NONE  # no fail-safe STOP since boot
_STOP_REASONS = {
    STOP_REASON_NONE: "none",
    REASON_STALE: "STALE (nothing fresh for the 500 ms watchdog)",
    REASON_MALFORMED: "MALFORMED (a frame or host Action it refused)",
    REASON_UNKNOWN: "UNKNOWN (too many NaN ranges)",
}


def stop_reason_text(reason: int) -> str:
    """Telemetry.stop_reason in words: 'none', or the reason's name and what it means."""
    return _STOP_REASONS.get(int(reason), f"reason {int(reason)}")
