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
MODEL, SCORES, INPUT, ACTION, ARGS, BLOB, H = (0x20010000, 0x20010100, 0x20010200, 0x20010300,
                                               0x20010320, 0x20012000, 0x20014000)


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


def _driver(runner, model: fp.FixedPointNavHD, s: np.ndarray) -> tuple[np.ndarray, int, int]:
    """navhd_m4_infer, the assembly behind navhd_infer (infer_m4.S), called directly: (scores,
    action in r0, dimensions summed in r1). navhd_infer_early, its C wrapper with the same
    answer, is not linked into the image (nothing there asks for the dimensions)."""
    from unicorn.arm_const import UC_ARM_REG_R1

    u = s.astype(np.int64) & 0xFFFF
    args = [int(u[j] | u[j + 1] << 16) for j in range(0, 8, 2)]
    count = 0 if model.early_exit is None else model.early_exit.count
    args += [count, 16 - model.shift, model.shift]
    runner.uc.mem_write(ARGS, struct.pack("<7I", *args))
    action = runner.call("navhd_m4_infer", (MODEL, ARGS, H, SCORES)).result
    got = np.frombuffer(bytes(runner.uc.mem_read(SCORES, 16)), dtype="<i4")
    return got, action, runner.uc.reg_read(UC_ARM_REG_R1)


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
        got, action, dims = _driver(runner, model, s)
        assert np.array_equal(got, ws) and action == wa and dims == wd
    # the work is the dimensions summed: fewer dimensions, fewer instructions; a stop at 32
    # dimensions under 900 (846 measured), a full sum past two checkpoints at most 2 x 120 above
    # the full path (firmware/README.md)
    assert max(counts[32]) < min(counts[64]) < min(counts[256])
    assert max(counts[32]) < 900
    _load(runner, fp.from_blob(shipped_blob()))
    full = max(_infer(runner, s)[2] for s in inputs[:8])
    assert max(counts[256]) <= full + 2 * 120


def _with_tables(model: fp.FixedPointNavHD, s: np.ndarray, dims: tuple[int, ...],
                 quantiles: tuple[float, ...]) -> fp.FixedPointNavHD:
    """The model with checkpoints at dims, each table one threshold: that quantile of the
    inputs' top-2 margins of the partial scores there (stops at each, and full sums)."""
    from navhd.export.early_exit import to_table

    h = fp.sin_features(model, s)
    tables = []
    for m, q in zip(dims, quantiles, strict=True):
        p = np.sort(fp.partial_scores(model, fp.checkpoint_acc(model, h, m), m), axis=1)
        t = float(np.quantile(p[:, -1] - p[:, -2], q))
        tables.append(to_table(model, m, np.full((model.k, model.k), t)))
    return replace(model, early_exit=fp.EarlyExit(fp.RULE_STAT, np.array(dims),
                                                  np.array(tables)))


def test_early_exit_edges_under_unicorn():
    """The assembly driver where its branches part: a checkpoint at fine_start (shifted there,
    not again after it), no fine part, four checkpoints, no shift, a checkpoint past the fine
    part's start of another split; scores, action and dimensions as the reference's."""
    runner = _runner()
    _, base, inputs = early_models()[0]
    for fine_start, fine_shift, dims, quantiles in (
            (64, 2, (32, 64), (0.5, 0.2)),
            (32, 2, (32,), (0.3,)),
            (256, 2, (32, 64, 128, 200), (0.6, 0.4, 0.2, 0.1)),
            (128, 0, (16, 64, 128), (0.5, 0.3, 0.1)),
            (192, 3, (48,), (0.5,))):
        model = replace(base, fine_start=fine_start, fine_shift=fine_shift, early_exit=None)
        model.k_q = fp.fold_k(model.c_q, model.b_phase, model.c_weights())
        fp.check_score_range(model)
        model = _with_tables(model, inputs, dims, quantiles)
        _load(runner, model)
        want_s, want_a, want_d = fp.infer_early(model, inputs)
        assert len(set(want_d.tolist())) >= 2, fine_start
        for s, ws, wa, wd in zip(inputs, want_s, want_a, want_d, strict=True):
            got, action, _ = _infer(runner, s)
            assert np.array_equal(got, ws) and action == wa, (fine_start, dims)
            got, action, summed = _driver(runner, model, s)
            assert np.array_equal(got, ws) and action == wa and summed == wd, (fine_start, dims)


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


def answer_with(link, model: fp.FixedPointNavHD, seed: int) -> np.ndarray:
    """Send `model` (as the version after the shipped one) to the booted image, check its
    answers to 40 seeded RangeArrays against the reference; the dimensions the reference summed
    on those it infers (not a fail-safe STOP)."""
    from navhd.wire import Hello

    old = fp.from_blob(shipped_blob())
    link.expect(Hello.TYPE_ID, timeout=5.0)
    model = replace(model, version=old.version + 1)
    assert _send_model(link, fp.to_blob(model), model.version) == model.version
    frames = _frames(np.random.default_rng(seed), 40)
    _check_answers(link, model, frames)
    plain = [r for r in frames if len(r) == 8 and np.isnan(r).sum() <= 2]
    return fp.infer_early(model, np.vstack([fp.observe_q15(np.array(r, np.float32), model)
                                            for r in plain]))[2]


def test_qemu_answers_with_an_early_exit_model(qemu_link):
    _, model, _ = early_models()[0]
    dims = answer_with(qemu_link, model, seed=5)
    assert len(set(dims.tolist())) >= 2  # the frames cover early stops and full sums
