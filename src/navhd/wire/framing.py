"""Serial-link framing, the Python twin of firmware/src/frame.c.

Raw frame before COBS, little-endian: type u8 | seq u8 | len u16 | payload | crc32 u32, the CRC
(zlib.crc32) over type..payload. On the wire: COBS(raw) then one 0x00 delimiter.
"""
from __future__ import annotations

import struct
import zlib
from collections import Counter
from dataclasses import dataclass

from navhd.wire.messages import MAX_PAYLOAD, MESSAGES, WireMessage
from navhd.wire.status import Status, WireError

HEADER = 4
TRAILER = 4
MAX_RAW = HEADER + MAX_PAYLOAD + TRAILER
MAX_ENCODED = MAX_RAW + MAX_RAW // 254 + 1 + 1  # COBS worst case + delimiter


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode `data` (no delimiter appended)."""
    out = bytearray([0])
    code_at, code = 0, 1
    for byte in data:
        if byte == 0:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
            continue
        out.append(byte)
        code += 1
        if code == 0xFF:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
    out[code_at] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Decode one COBS block (delimiter removed). Raises WireError(TRUNCATED) when malformed."""
    out = bytearray()
    i = 0
    while i < len(data):
        code = data[i]
        i += 1
        if code == 0 or i + code - 1 > len(data):
            raise WireError(Status.TRUNCATED, "COBS code points past the end of the frame")
        run = data[i : i + code - 1]
        if 0 in run:
            raise WireError(Status.TRUNCATED, "0x00 inside a COBS block")
        out += run
        i += code - 1
        if code != 0xFF and i < len(data):
            out.append(0)
    return bytes(out)


def encode_frame(msg_type: int, seq: int, fields: WireMessage) -> bytes:
    """One complete wire frame (delimiter included).

    Args:
        msg_type: frame type byte (the message class's TYPE_ID).
        seq: sender's sequence number, 0..255.
        fields: a message dataclass from navhd.wire.messages of that type.
    """
    cls = MESSAGES.get(msg_type)
    if cls is None:
        raise WireError(Status.UNKNOWN_TYPE, f"no message has type {msg_type}")
    if not isinstance(fields, cls):
        raise WireError(Status.BAD_VALUE, f"type {msg_type} needs {cls.__name__} fields")
    if not 0 <= seq <= 255:
        raise WireError(Status.BAD_VALUE, f"seq {seq} outside 0..255")
    payload = fields.encode()
    body = struct.pack("<BBH", msg_type, seq, len(payload)) + payload
    return cobs_encode(body + struct.pack("<I", zlib.crc32(body))) + b"\x00"


def parse_frame(block: bytes) -> tuple[int, int, WireMessage]:
    """Parse one frame (COBS block without its delimiter) -> (type, seq, fields).

    Checks, in the firmware's order: COBS, minimum size, CRC, length field, type, payload.
    """
    raw = cobs_decode(block)
    if len(raw) < HEADER + TRAILER:
        raise WireError(Status.TRUNCATED, f"{len(raw)} bytes is shorter than header + CRC")
    body = raw[:-TRAILER]
    (crc,) = struct.unpack_from("<I", raw, len(body))
    if zlib.crc32(body) != crc:
        raise WireError(Status.BAD_CRC, "CRC-32 mismatch")
    msg_type, seq, length = struct.unpack_from("<BBH", body)
    present = len(body) - HEADER
    if length > MAX_PAYLOAD:
        raise WireError(Status.BAD_LENGTH, f"length {length} above {MAX_PAYLOAD}")
    if length > present:
        raise WireError(Status.TRUNCATED, f"length {length} but {present} payload bytes")
    if length < present:
        raise WireError(Status.BAD_LENGTH, f"length {length} but {present} payload bytes")
    cls = MESSAGES.get(msg_type)
    if cls is None:
        raise WireError(Status.UNKNOWN_TYPE, f"no message has type {msg_type}")
    return msg_type, seq, cls.decode(body[HEADER:])


@dataclass(frozen=True)
class Frame:
    """One valid frame from FrameDecoder.feed."""

    msg_type: int
    seq: int
    fields: WireMessage


@dataclass(frozen=True)
class FrameErrorReport:
    """One refused frame from FrameDecoder.feed."""

    status: Status
    detail: str


class FrameDecoder:
    """Streaming decoder: feed it bytes as they arrive, get frames and errors back.

    `counts[Status]` counts every frame ended with each status (OK included), like the
    firmware's navhd_frame_decoder_t.counts; `seq_gaps` counts frames missing by sequence.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overflow = False
        self.counts: Counter[Status] = Counter()
        self.seq_gaps = 0
        self._last_seq: int | None = None

    def feed(self, data: bytes) -> list[Frame | FrameErrorReport]:
        out: list[Frame | FrameErrorReport] = []
        for byte in data:
            if byte:
                if len(self._buf) < MAX_ENCODED:
                    self._buf.append(byte)
                else:
                    self._overflow = True
                continue
            if self._overflow:
                out.append(FrameErrorReport(Status.OVERSIZE, "frame longer than any message"))
            elif self._buf:
                try:
                    msg_type, seq, fields = parse_frame(bytes(self._buf))
                except WireError as exc:
                    out.append(FrameErrorReport(exc.status, str(exc)))
                else:
                    if self._last_seq is not None:
                        self.seq_gaps += (seq - self._last_seq - 1) % 256
                    self._last_seq = seq
                    out.append(Frame(msg_type, seq, fields))
            else:
                continue
            self.counts[out[-1].status if isinstance(out[-1], FrameErrorReport) else
                        Status.OK] += 1
            self._buf.clear()
            self._overflow = False
        return out
