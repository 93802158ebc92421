"""The Python wire codec: round trips, golden vectors (shared with the C tests), malformed frames,
and that the generated code is current."""
from __future__ import annotations

import math
import random

import pytest

from navhd.wire import (
    Action,
    FrameDecoder,
    FrameErrorReport,
    Hello,
    ModelChunk,
    RangeArray,
    Stamp,
    Status,
    Telemetry,
    WireError,
    cobs_decode,
    cobs_encode,
    encode_frame,
    msggen,
    vectors,
)
from navhd.wire.framing import MAX_ENCODED


def _same(a: object, b: object) -> bool:
    """Dataclass equality where NaN equals NaN (REP 117 ranges and 'no score' are NaN)."""
    fa, fb = vars(a), vars(b)
    for key in fa:
        x, y = fa[key], fb[key]
        xs, ys = (x, y) if isinstance(x, list) else ([x], [y])
        if len(xs) != len(ys):
            return False
        for u, v in zip(xs, ys, strict=True):
            if isinstance(u, float) and math.isnan(u):
                if not (isinstance(v, float) and math.isnan(v)):
                    return False
            elif u != v:
                return False
    return True


def test_generated_code_is_current():
    assert msggen.main(["--check"]) == 0


def test_golden_vectors_file_is_what_the_codec_writes():
    path = vectors.WIRE_VECTORS_H
    assert path.read_text() == vectors.wire_vectors_header(), "run python -m navhd.export.tables"


@pytest.mark.parametrize("name,seq,msg", vectors.valid_vectors(), ids=lambda v: str(v)[:20])
def test_golden_frames_decode_back(name, seq, msg):
    frames = FrameDecoder().feed(encode_frame(msg.TYPE_ID, seq, msg))
    assert len(frames) == 1 and not isinstance(frames[0], FrameErrorReport), frames
    assert frames[0].msg_type == msg.TYPE_ID and frames[0].seq == seq
    # float32 on the wire: compare with the value after one float32 round trip
    again = type(msg).decode(msg.encode())
    assert _same(frames[0].fields, again)


def test_every_malformed_class_reported_and_counted():
    dec = FrameDecoder()
    good = encode_frame(RangeArray.TYPE_ID, 0, RangeArray(ranges=[1.0] * 8))
    expected: dict[Status, int] = {}
    for name, data, status in vectors.malformed_vectors():
        out = dec.feed(data + good)
        assert isinstance(out[0], FrameErrorReport) and out[0].status == status, name
        assert not isinstance(out[1], FrameErrorReport), f"no resync after {name}"
        expected[status] = expected.get(status, 0) + 1
    for status, count in expected.items():
        assert dec.counts[status] == count
    assert {Status.BAD_CRC, Status.BAD_LENGTH, Status.UNKNOWN_TYPE, Status.TRUNCATED,
            Status.OVERSIZE} <= set(expected)


def test_cobs_round_trip_random():
    rng = random.Random(3)
    for length in list(range(0, 600, 13)) + [253, 254, 255, 508, 509]:
        data = bytes(rng.choice([0, rng.randrange(1, 256)]) for _ in range(length))
        enc = cobs_encode(data)
        assert 0 not in enc and len(enc) <= length + length // 254 + 1
        assert cobs_decode(enc) == data


def test_streaming_split_anywhere():
    msgs = [msg for _, _, msg in vectors.valid_vectors()]
    wire = b"".join(encode_frame(m.TYPE_ID, i, m) for i, m in enumerate(msgs))
    rng = random.Random(5)
    dec = FrameDecoder()
    out = []
    i = 0
    while i < len(wire):
        step = rng.randrange(1, 40)
        out += dec.feed(wire[i : i + step])
        i += step
    assert [f.msg_type for f in out] == [m.TYPE_ID for m in msgs]
    assert dec.counts[Status.OK] == len(msgs)
    assert dec.seq_gaps == 0


def test_seq_gaps_counted():
    dec = FrameDecoder()
    for seq in (250, 251, 254, 1):  # 252, 253 lost, then 255, 0 lost
        dec.feed(encode_frame(Hello.TYPE_ID, seq, Hello()))
    assert dec.seq_gaps == 4


def test_encode_refuses_bad_fields():
    with pytest.raises(WireError) as err:
        RangeArray(ranges=[1.0] * 129).encode()
    assert err.value.status == Status.BAD_LENGTH
    with pytest.raises(WireError):
        Action(scores=[1.0, 2.0]).encode()
    with pytest.raises(WireError):
        Hello(num_sensors=300).encode()
    with pytest.raises(WireError):
        encode_frame(99, 0, Hello())
    with pytest.raises(WireError):
        encode_frame(Hello.TYPE_ID, 256, Hello())
    with pytest.raises(WireError):
        encode_frame(Hello.TYPE_ID, 0, Action())


def test_telemetry_fail_safe_fields_round_trip():
    # the last fields: a decoder that stopped at model_version would leave them behind
    for reason in (Telemetry.STOP_REASON_NONE, Action.REASON_STALE, Action.REASON_MALFORMED,
                   Action.REASON_UNKNOWN, 0xFF):
        t = Telemetry(watchdog_trips=7, model_version=3, host_action_timeouts=5,
                      malformed_actions=2**32 - 1, stop_reason=reason)
        payload = t.encode()
        assert len(payload) == Telemetry.MIN_SIZE == Telemetry.MAX_SIZE == 53
        back = Telemetry.decode(payload)
        assert (back.host_action_timeouts, back.malformed_actions, back.stop_reason) == (
            5, 2**32 - 1, reason)
        assert (back.watchdog_trips, back.model_version) == (7, 3)
    assert Telemetry().stop_reason == Telemetry.STOP_REASON_NONE == 0
    with pytest.raises(WireError):
        Telemetry(stop_reason=256).encode()
    with pytest.raises(WireError):  # a Telemetry of protocol 1 (44 bytes) is refused
        Telemetry.decode(Telemetry().encode()[:44])


def test_maximal_frames_fit_the_bound():
    big = [
        RangeArray(Stamp(-5, 1), 9, [1.2345] * 128),
        ModelChunk(1, 2, 3, 4, list(range(1, 193))),
        Telemetry(uptime_ms=2**32 - 1, host_action_timeouts=2**32 - 1,
                  malformed_actions=2**32 - 1, stop_reason=0xFF),
    ]
    for msg in big:
        wire = encode_frame(msg.TYPE_ID, 255, msg)
        assert len(wire) <= MAX_ENCODED


def test_decode_refuses_trailing_and_short_payloads():
    payload = Hello().encode()
    with pytest.raises(WireError):
        Hello.decode(payload + b"\0")
    with pytest.raises(WireError):
        Hello.decode(payload[:-1])
