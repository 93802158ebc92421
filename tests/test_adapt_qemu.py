"""On-board learning with the REAL firmware image under QEMU (mps2-an386, UART0 on a TCP socket).

Learning is off at boot (host labels are refused as ever); an AdaptCommand switches it on; then
corrective labels (Actions of reason COMMANDED, stamped with the decision they correct) and
too-close frames (the on-board reward) change C, so the decisions on fixed probe frames change;
READ sends the running model back as ModelChunks, which must be the Python reference's adapted
blob bit for bit (navhd.export.adapt replaying the same frames and labels); ROLLBACK puts the
flashed C back, and the probes are answered as before learning.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Iterator

import numpy as np
import pytest

pytestmark = [pytest.mark.firmware, pytest.mark.slow]

NAN4 = [math.nan] * 4
SEED = 16


@pytest.fixture
def link(firmware_image) -> Iterator:
    from qemu_board import Qemu

    from navhd import wire
    from navhd.wire.link import FrameLink

    with Qemu(firmware_image) as q:
        lnk = FrameLink.tcp("127.0.0.1", q.port)
        try:
            lnk.expect(wire.Hello.TYPE_ID, timeout=10.0)  # the boot Hello (QEMU waits for us)
            yield lnk
        finally:
            lnk.close()


def command(link, cmd: int, **fields):
    from navhd import wire

    link.send(wire.AdaptCommand(command=cmd, **fields))
    return link.expect(wire.AdaptCommand.TYPE_ID, timeout=2.0).fields


def decide(link, stamp: int, ranges: list[float]):
    from navhd import wire

    link.send(wire.RangeArray(header=wire.Stamp(stamp, 0), layout_version=0, ranges=ranges))
    a = link.expect(wire.Action.TYPE_ID, timeout=2.0).fields
    assert (a.header.sec, a.reason) == (stamp, wire.Action.REASON_GREEDY)
    return a


def label(stamp: int, action: int):
    from navhd import wire

    return wire.Action(header=wire.Stamp(stamp, 0), action=action, scores=list(NAN4),
                       model_version=0, source=wire.Action.SOURCE_TELEOP,
                       reason=wire.Action.REASON_COMMANDED)


def read_back(link) -> bytes:
    """AdaptCommand READ: the ModelChunks that follow, assembled and checked."""
    from navhd import wire

    command(link, wire.AdaptCommand.READ)
    blob, total, crc = b"", None, None
    while total is None or len(blob) < total:
        c = link.expect(wire.ModelChunk.TYPE_ID, timeout=2.0).fields
        assert c.offset == len(blob)
        total, crc = c.total_size, c.crc32
        blob += bytes(c.data)
    assert zlib.crc32(blob) == crc
    return blob


def test_adaptation_changes_c_and_decisions_reads_back_and_rolls_back(link):
    from navhd_bringup.qemu import shipped_blob

    from navhd import wire
    from navhd.export import adapt
    from navhd.export.fixed_point import decide as ref_decide
    from navhd.export.fixed_point import from_blob, observe_q15, ranges_to_mm

    rng = np.random.default_rng(SEED)
    flashed = shipped_blob()
    model = from_blob(flashed)
    probes = [rng.uniform(0.2, 4.0, 8).round(3).tolist() for _ in range(24)]
    before = [decide(link, 100 + i, p).action for i, p in enumerate(probes)]
    assert before == [ref_decide(model, p)[0] for p in probes]
    # off at boot: a label is refused, and nothing is learnt
    link.send(label(100, (before[0] + 1) % 4))
    assert command(link, wire.AdaptCommand.STATUS).command == wire.AdaptCommand.OFF
    assert read_back(link) == flashed

    rate, step, close = 200, 8, 300
    mode = wire.AdaptCommand.IMITATION | wire.AdaptCommand.REINFORCE
    answer = command(link, mode, rate=rate, max_step=step, close_mm=close,
                     rollback_below=-32000)
    assert (answer.command, answer.updates, answer.frames) == (mode, 0, 0)
    ref = adapt.Learner(model, mode, rate, step, close, -32000)
    for t in range(40):
        ranges = rng.uniform(0.2, 4.0, 8).round(3)
        if t % 5 == 4:
            ranges[rng.integers(8)] = 0.1  # too close: the reward punishes the last action
        stamp = 1000 + t
        got = decide(link, stamp, ranges.tolist()).action
        want, _ = ref.decide((stamp, 0), observe_q15(ranges, model))
        assert got == want, t
        ref.observe(adapt.nearest_mm(ranges_to_mm(ranges)))
        teacher = int(rng.integers(4))
        link.send(label(stamp, teacher))
        ref.label((stamp, 0), teacher)
    status = command(link, wire.AdaptCommand.STATUS)
    assert (status.updates, status.refused, status.frames) == (ref.updates, ref.refused, 40)
    assert status.reward_avg == ref.reward_avg_q8
    assert ref.updates > 10

    assert command(link, wire.AdaptCommand.OFF).command == wire.AdaptCommand.OFF
    adapted = read_back(link)  # learning off: the adapted C still runs
    assert adapted == adapt.adapted_blob(flashed, ref.c_q, ref.k_q)
    changed = int(np.sum(from_blob(adapted).c_q != model.c_q))
    assert changed > 100, changed
    after = [decide(link, 200 + i, p).action for i, p in enumerate(probes)]
    assert after == [ref_decide(from_blob(adapted), p)[0] for p in probes]
    assert after != before  # the decisions changed

    assert command(link, wire.AdaptCommand.ROLLBACK).command == wire.AdaptCommand.OFF
    assert read_back(link) == flashed
    assert [decide(link, 300 + i, p).action for i, p in enumerate(probes)] == before


def test_low_reward_rolls_back_by_itself(link):
    from navhd_bringup.qemu import shipped_blob

    from navhd import wire

    command(link, wire.AdaptCommand.REINFORCE, rate=255, max_step=8, close_mm=300,
            rollback_below=-20 * 256)
    rolled = None
    for t in range(80):
        link.send(wire.RangeArray(header=wire.Stamp(t + 1, 0), layout_version=0,
                                  ranges=[0.1] + [2.0] * 7))
        assert link.expect(wire.Action.TYPE_ID, timeout=2.0).fields.header.sec == t + 1
        while (frame := link.recv(0.05)) is not None:  # what follows the Action, if anything
            if frame.msg_type == wire.AdaptCommand.TYPE_ID:
                rolled = frame.fields
        if rolled is not None:
            break
    assert rolled is not None, "no rollback within 80 too-close frames"
    assert rolled.rolled_back == 1 and rolled.command == wire.AdaptCommand.OFF
    assert rolled.frames >= 32  # not before the warm-up (NAVHD_ADAPT_WARMUP)
    assert read_back(link) == shipped_blob()
