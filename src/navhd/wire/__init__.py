"""The serial wire format between the host and the Cortex-M4 firmware.

Messages (generated from navhd_msgs/msg by navhd.wire.msggen) are plain dataclasses; frames are
COBS-stuffed, 0x00-delimited, typed, sequenced and CRC-32 checked:

    >>> from navhd.wire import Action, FrameDecoder, encode_frame
    >>> wire = encode_frame(Action.TYPE_ID, 7, Action(action=Action.FORWARD))
    >>> FrameDecoder().feed(wire)[0].fields.action
    1
"""
from navhd.wire.framing import (
    Frame,
    FrameDecoder,
    FrameErrorReport,
    cobs_decode,
    cobs_encode,
    encode_frame,
    parse_frame,
)
from navhd.wire.messages import (
    MAX_PAYLOAD,
    MESSAGES,
    Action,
    AdaptCommand,
    DriveMode,
    Hello,
    ModelChunk,
    RangeArray,
    Stamp,
    Telemetry,
    WireMessage,
)
from navhd.wire.status import Status, WireError

__all__ = [
    "MAX_PAYLOAD",
    "MESSAGES",
    "Action",
    "AdaptCommand",
    "DriveMode",
    "Frame",
    "FrameDecoder",
    "FrameErrorReport",
    "Hello",
    "ModelChunk",
    "RangeArray",
    "Stamp",
    "Status",
    "Telemetry",
    "WireError",
    "WireMessage",
    "cobs_decode",
    "cobs_encode",
    "encode_frame",
    "parse_frame",
]
