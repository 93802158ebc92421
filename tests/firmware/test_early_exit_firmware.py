"""Early exit (blob format 3) in the real firmware: the SMLAD assembly under unicorn gives the
Python reference's (navhd.export.fixed_point.infer_early) partial scores, actions and dimensions
summed, a format 3 blob without checkpoints costs exactly the full path's instructions, and the
image under QEMU answers RangeArrays with an early-exit model sent in ModelChunk frames as the
reference decides. The models are golden.early_models (seeded, no trained checkpoint needed)."""
from __future__ import annotations

import struct
from dataclasses import replace

import numpy as np
import pytest
from qemu_board import build_image, shipped_blob
from test_qemu_firmware import _check_answers, _frames, _send_model

from navhd.export import fixed_point as fp
from navhd.export.golden import early_models

pytestmark = pytest.mark.firmware
MODEL, SCORES, INPUT, ACTION, DIMS, BLOB = (0x20010000, 0x20010100, 0x20010200, 0x20010300,
                                            0x20010310, 0x20012000)


def _runner():
    from navhd.export.thumbcount import ThumbRunner

    return ThumbRunner(build_image("nrf52833", "navhd_fw"))


def _load(runner, model: fp.FixedPointNavHD) -> None:
    blob = fp.to_blob(model)
    runner.uc.mem_write(BLOB, blob)
    assert runner.call_args("navhd_model_parse", (MODEL, BLOB, len(blob))) == 0


def _infer(runner, s: np.ndarray) -> tuple[np.ndarray, int, int]:
    runner.uc.mem_write(INPUT, s.astype("<i2").tobytes())
    count = runner.call("navhd_infer", (MODEL, INPUT, 8, SCORES), stack_args=(4, ACTION))
    assert count.result == 0
    got = np.frombuffer(bytes(runner.uc.mem_read(SCORES, 16)), dtype="<i4")
    return got, runner.uc.mem_read(ACTION, 1)[0], count.instructions


def test_early_exit_bit_exact_under_unicorn():
    runner = _runner()
    name, model, inputs = early_models()[0]
    assert name == "early_shipped"
    _load(runner, model)
    want_s, want_a, want_d = fp.infer_early(model, inputs)
    assert set(want_d.tolist()) == {32, 64, 256}  # stops at each checkpoint, and full sums
    counts = {}
    for s, ws, wa, wd in zip(inputs, want_s, want_a, want_d, strict=True):
        got, action, instructions = _infer(runner, s)
        assert np.array_equal(got, ws) and action == wa
        counts.setdefault(int(wd), set()).add(instructions)
        runner.uc.mem_write(INPUT, s.astype("<i2").tobytes())
        assert runner.call_args("navhd_infer_early", (MODEL, INPUT, SCORES, ACTION),
                                stack_args=(DIMS,)) == 0
        assert struct.unpack("<H", bytes(runner.uc.mem_read(DIMS, 2)))[0] == wd
    # the work is the dimensions summed: fewer dimensions, fewer instructions; a stop at 32
    # dimensions under 900 (846 measured), a full sum past two checkpoints at most 2 x 120 above
    # the full path (firmware/README.md)
    assert max(counts[32]) < min(counts[64]) < min(counts[256])
    assert max(counts[32]) < 900
    _load(runner, fp.from_blob(shipped_blob()))
    full = max(_infer(runner, s)[2] for s in inputs[:8])
    assert max(counts[256]) <= full + 2 * 120


def test_no_checkpoint_costs_the_full_path():
    """Format 3 with zero checkpoints, format 2 of the same model, and the shipped model: the
    same scores and the same instruction count as today's full path."""
    runner = _runner()
    _, model, inputs = early_models()[0]
    plain = replace(model, early_exit=None)
    none = replace(model, early_exit=fp.EarlyExit(fp.RULE_NONE, np.zeros(0, np.int64),
                                                  np.zeros((0, 20), np.int64)))
    want, _ = fp.infer(model, inputs)
    seen = []
    for m in (plain, none):
        _load(runner, m)
        for s, w in zip(inputs[:4], want[:4], strict=True):
            got, _, instructions = _infer(runner, s)
            assert np.array_equal(got, w)
            seen.append(instructions)
    assert len(set(seen)) == 1
    _load(runner, fp.from_blob(shipped_blob()))
    assert _infer(runner, inputs[0])[2] == seen[0]


def test_qemu_answers_with_an_early_exit_model(qemu_link):
    from navhd.wire import Hello

    link = qemu_link
    old = fp.from_blob(shipped_blob())
    link.expect(Hello.TYPE_ID, timeout=5.0)
    _, model, _ = early_models()[0]
    model = replace(model, version=old.version + 1)
    assert _send_model(link, fp.to_blob(model), model.version) == model.version
    frames = _frames(np.random.default_rng(5), 40)
    _check_answers(link, model, frames)
    # the frames cover early stops and full sums
    plain = [r for r in frames if len(r) == 8 and np.isnan(r).sum() <= 2]
    _, _, dims = fp.infer_early(model, np.vstack([fp.observe_q15(np.array(r, np.float32),
                                                                 model) for r in plain]))
    assert len(set(dims.tolist())) >= 2
