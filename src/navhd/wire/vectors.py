"""Golden wire vectors: frames the Python codec writes, which the C host tests check byte for byte.

`python -m navhd.export.tables` writes firmware/test/golden/wire_vectors.h (via
`generated_files`). It holds, for every vector, the message as a C initializer and its encoded
frame; and malformed frames with the status each must be refused with. src/test/test_wire.py checks
the committed file equals what the codec writes now.
"""
from __future__ import annotations

import math
import struct
import zlib
from dataclasses import fields as dc_fields
from pathlib import Path

from navhd.wire.framing import cobs_encode, encode_frame
from navhd.wire.messages import (
    MAX_PAYLOAD,
    Action,
    DriveMode,
    Hello,
    ModelChunk,
    RangeArray,
    Stamp,
    Telemetry,
    WireMessage,
)
from navhd.wire.status import Status

REPO = Path(__file__).resolve().parents[3]
WIRE_VECTORS_H = REPO / "firmware" / "test" / "golden" / "wire_vectors.h"

_SNAKE = {
    "Hello": "hello", "RangeArray": "range_array", "Action": "action",
    "Telemetry": "telemetry", "ModelChunk": "model_chunk", "DriveMode": "drive_mode",
}
# float32 whose four bytes are all non-zero: long COBS runs (0xFF code blocks)
_NONZERO = struct.unpack("<f", bytes([0x19, 0x04, 0x9E, 0x3F]))[0]


def valid_vectors() -> list[tuple[str, int, WireMessage]]:
    """(name, seq, message) for every golden frame: empty, typical, maximal, special values."""
    inf, nan = math.inf, math.nan
    return [
        ("hello_default", 0, Hello()),
        ("hello_firmware", 1, Hello(protocol_version=Hello.PROTOCOL_VERSION,
                                    firmware_version=0x000102, model_version=7,
                                    num_sensors=8, num_actions=4)),
        ("range_array_empty", 2, RangeArray()),
        ("range_array_8", 3, RangeArray(Stamp(12, 345_000_000), 3,
                                        [0.25, 1.5, inf, -inf, nan, 0.0, 3.999, 0.02])),
        ("range_array_max_nonzero", 255, RangeArray(Stamp(-1, 999_999_999), 0xFFFFFFFF,
                                                    [_NONZERO] * 128)),
        ("action_stop", 4, Action()),
        ("action_forward", 5, Action(Stamp(7, 8), Action.FORWARD, [1.5, -2.25, nan, 1e-30],
                                     42, Action.SOURCE_FIRMWARE, Action.REASON_GREEDY)),
        ("telemetry", 6, Telemetry(Stamp(100, 1), 123456, 0.2, 5123, 10240, 1000, 3, 2, 1, 42,
                                   1, 2, Action.REASON_MALFORMED)),
        ("telemetry_max", 11, Telemetry(Stamp(-1, 999_999_999), 0xFFFFFFFF, _NONZERO,
                                        0xFFFFFFFF, 0xFFFFFFFF, 0xFFFFFFFF, 0xFFFFFFFF,
                                        0xFFFFFFFF, 0xFFFFFFFF, 0xFFFFFFFF, 0xFFFFFFFF,
                                        0xFFFFFFFF, 0xFF)),
        ("model_chunk_empty", 7, ModelChunk(1, 0, 0, 0, [])),
        ("model_chunk_full", 8, ModelChunk(9, 6000, 192, 0xDEADBEEF,
                                           [(i * 37 + 1) % 256 for i in range(192)])),
        ("drive_mode_onboard", 9, DriveMode()),
        ("drive_mode_host", 10, DriveMode(DriveMode.HOST)),
    ]


def _raw(msg_type: int, seq: int, payload: bytes, length: int | None = None,
         crc: int | None = None) -> bytes:
    body = struct.pack("<BBH", msg_type, seq, len(payload) if length is None else length)
    body += payload
    return body + struct.pack("<I", zlib.crc32(body) if crc is None else crc)


def malformed_vectors() -> list[tuple[str, bytes, Status]]:
    """(name, wire bytes ending in 0x00, status the decoder must report) for each error class."""
    good = RangeArray(Stamp(1, 2), 1, [1.0] * 8).encode()
    rt = RangeArray.TYPE_ID
    frame = lambda raw: cobs_encode(raw) + b"\x00"  # noqa: E731
    flipped = bytearray(_raw(rt, 1, good))
    flipped[20] ^= 0x10  # one payload bit, after the CRC was computed
    return [
        ("bad_crc", frame(_raw(rt, 1, good, crc=0x12345678)), Status.BAD_CRC),
        ("flipped_bit", frame(bytes(flipped)), Status.BAD_CRC),
        ("too_short_for_header", frame(b"\x02\x01\x00"), Status.TRUNCATED),
        ("cobs_code_past_end", b"\x09\x02\x01\x00", Status.TRUNCATED),
        ("length_above_payload", frame(_raw(rt, 1, good, length=len(good) + 4)),
         Status.TRUNCATED),
        ("length_below_payload", frame(_raw(rt, 1, good, length=len(good) - 4)),
         Status.BAD_LENGTH),
        ("length_above_max", frame(_raw(rt, 1, good, length=MAX_PAYLOAD + 1)),
         Status.BAD_LENGTH),
        ("count_exceeds_payload", frame(_raw(rt, 1, good[:12] + b"\x09" + good[13:])),
         Status.BAD_LENGTH),
        ("count_above_bound", frame(_raw(rt, 1, good[:12] + b"\x81" + good[13:])),
         Status.BAD_LENGTH),
        ("payload_wrong_size", frame(_raw(Hello.TYPE_ID, 1, b"\x01" * 11)), Status.BAD_LENGTH),
        ("unknown_type", frame(_raw(0x7F, 1, good)), Status.UNKNOWN_TYPE),
        ("type_zero", frame(_raw(0, 1, b"")), Status.UNKNOWN_TYPE),
        ("oversize", b"\x01" * 2000 + b"\x00", Status.OVERSIZE),
    ]


def _c_float(x: float) -> str:
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "-INFINITY"
    return f"{float(x).hex()}f"


def _c_value(value: object) -> str:
    if isinstance(value, Stamp):
        return f"{{{value.sec}, {value.nanosec}u}}"
    if isinstance(value, float):
        return _c_float(value)
    if isinstance(value, int):
        return str(value) + ("u" if value >= 0 else "")
    raise TypeError(f"no C literal for {value!r}")


def _c_msg(msg: WireMessage) -> str:
    parts = []
    for f in dc_fields(msg):
        value = getattr(msg, f.name)
        if isinstance(value, list):
            bounded = f.default_factory is list  # bounded arrays default to [], fixed to zeros
            if bounded:
                parts.append(f".{f.name}_count = {len(value)}")
            if value:
                parts.append(f".{f.name} = {{" + ", ".join(_c_value(v) for v in value) + "}")
        else:
            parts.append(f".{f.name} = {_c_value(value)}")
    return "{" + ", ".join(parts) + "}"


def _c_bytes(data: bytes) -> str:
    lines = []
    for i in range(0, len(data), 16):
        lines.append("    " + ", ".join(f"0x{b:02X}" for b in data[i : i + 16]) + ",")
    return "\n".join(lines)


def wire_vectors_header() -> str:
    out = [
        "/* Golden wire vectors, generated by navhd.wire.vectors. Do not edit. */",
        "#ifndef NAVHD_GOLDEN_WIRE_VECTORS_H",
        "#define NAVHD_GOLDEN_WIRE_VECTORS_H",
        "#include <math.h>",
        "#include <stddef.h>",
        "#include <stdint.h>",
        '#include "navhd/msgs.h"',
        "",
        "typedef struct {",
        "    const char *name;",
        "    uint8_t type;",
        "    uint8_t seq;",
        "    const uint8_t *frame;",
        "    size_t frame_len;",
        "    navhd_msg_t msg;",
        "} golden_wire_t;",
        "",
        "typedef struct {",
        "    const char *name;",
        "    const uint8_t *bytes;",
        "    size_t len;",
        "    int status;",
        "} golden_malformed_t;",
        "",
    ]
    vecs = valid_vectors()
    for name, seq, msg in vecs:
        data = encode_frame(msg.TYPE_ID, seq, msg)
        out += [f"static const uint8_t golden_frame_{name}[{len(data)}] = {{", _c_bytes(data),
                "};"]
    out += ["", "static const golden_wire_t golden_wire[] = {"]
    for name, seq, msg in vecs:
        snake = _SNAKE[type(msg).__name__]
        out.append(f'    {{"{name}", {msg.TYPE_ID}, {seq}, golden_frame_{name}, '
                   f"sizeof golden_frame_{name},")
        out.append(f"     {{.{snake} = {_c_msg(msg)}}}}},")
    out += ["};", ""]
    bad = malformed_vectors()
    for name, data, _ in bad:
        out += [f"static const uint8_t golden_bad_{name}[{len(data)}] = {{", _c_bytes(data), "};"]
    out += ["", "static const golden_malformed_t golden_malformed[] = {"]
    for name, _, status in bad:
        out.append(f'    {{"{name}", golden_bad_{name}, sizeof golden_bad_{name}, '
                   f"{int(status)} /* {status.name} */}},")
    out += ["};", "", "#endif", ""]
    return "\n".join(out)


def generated_files() -> dict[Path, str]:
    return {WIRE_VECTORS_H: wire_vectors_header()}
