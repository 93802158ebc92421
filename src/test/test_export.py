"""navhd export: the fixed-point reference, the blob, the header, the CLI, the baselines."""
from __future__ import annotations

import math
import zlib

import numpy as np
import pytest
import torch

from navhd.export import fixed_point as fp
from navhd.export import tables
from navhd.export.baselines import (
    dnn_infer,
    pad_input_width,
    quantize_dnn,
    quantize_reacthd,
    reacthd_infer,
)

torch.set_num_threads(1)


def _params(seed: int = 0, n: int = 64, d: int = 8, k: int = 4):
    rng = np.random.default_rng(seed)
    return (rng.normal(0, 1.5, (n, d)), rng.uniform(0, 2 * math.pi, n),
            rng.uniform(-0.2, 0.2, (k, n)))


def test_generated_sources_are_current():
    assert tables.main(["--check"]) == 0


def test_blob_round_trip_and_refusals():
    B, b, C = _params()
    model = fp.quantize_navhd(B, b, C, np.full(8, 4.0), version=5)
    blob = fp.to_blob(model)
    assert len(blob) == fp.blob_size(64, 8, 4)
    back = fp.from_blob(blob)
    for name in ("b_q", "b_phase", "c_q", "k_q", "max_range_mm"):
        assert np.array_equal(getattr(back, name), getattr(model, name)), name
    assert (back.version, back.shift) == (5, model.shift)
    bad = bytearray(blob)
    bad[100] ^= 1
    with pytest.raises(ValueError, match="CRC"):
        fp.from_blob(bytes(bad))
    with pytest.raises(ValueError):
        fp.from_blob(blob[:-1])
    with pytest.raises(ValueError):
        fp.from_blob(b"XXXX" + blob[4:])
    # a format-1 blob (before the interpolated sine and the implied last row), CRC intact
    old = bytearray(blob)
    old[4:6] = (1).to_bytes(2, "little")
    old[-4:] = zlib.crc32(bytes(old[:-4])).to_bytes(4, "little")
    with pytest.raises(ValueError, match="format 1 is not supported.*navhd export"):
        fp.from_blob(bytes(old))


def test_last_row_is_implied_and_scores_are_centred():
    B, b, C = _params()
    model = fp.quantize_navhd(B, b, C, np.full(8, 4.0))
    assert model.c_q.shape == (3, 64) and model.k_q.shape == (3,) and model.k == 4
    assert len(fp.to_blob(model)) == fp.blob_size(64, 8, 4) == 24 + 16 + 1024 + 128 + 192 + 16
    s = np.random.default_rng(2).integers(0, 32768, (50, 8))
    scores, actions = fp.infer(model, s)
    assert scores.shape == (50, 4) and np.all(scores.astype(np.int64).sum(axis=1) == 0)
    # the implied row: the same scores as a plain [k, n] product with minus the sum of the rows
    acc = (s.astype(np.int64) @ model.b_q.astype(np.int64).T) & 0xFFFFFFFF
    phase = ((acc << model.shift) + (model.b_phase.astype(np.int64) << 16)) & 0xFFFFFFFF
    full_k = np.append(model.k_q.astype(np.int64), -model.k_q.astype(np.int64).sum())
    assert np.array_equal(fp.sin_q14(phase) @ model.full_c().T - full_k, scores)
    assert np.array_equal(actions, scores.argmax(axis=1))


def test_small_c_dimensions_are_moved_last_with_finer_steps():
    B, b, C = _params(n=64)
    C = C * np.geomspace(0.02, 1.0, 64)  # dimensions of unequal weight
    model = fp.quantize_navhd(B, b, C, np.full(8, 4.0))
    assert model.fine_shift == fp.FINE_SHIFT and 0 < model.fine_start < 64
    assert model.fine_start % 4 == 0 and 64 - model.fine_start <= 32
    assert np.array_equal(model.c_weights()[: model.fine_start], [4] * model.fine_start)
    # the fine dimensions are the ones with the smallest centred C: their rows of B are those
    Cc = (C - C.mean(axis=0))[:3]
    peak = np.abs(Cc).max(axis=0)
    fine_rows = {tuple(r) for r in model.b_q[model.fine_start :]}
    order = np.argsort(peak, kind="stable")[: 64 - model.fine_start]
    turns = B[order] / math.pi * 2.0 ** (17 - model.shift)
    assert fine_rows == {tuple(r) for r in np.rint(turns).astype(np.int16)}
    # and the float score scale is the fine step
    assert model.score_scale == pytest.approx(np.abs(Cc).max() / 127 / 4 / 32768, rel=1e-6)


def test_interpolated_sine():
    phase = np.arange(0, 2**32, 4099 * 977, dtype=np.int64)
    want = 16384 * np.sin(2 * math.pi * phase / 2**32) - 0.5
    got = fp.sin_q14(phase)
    assert np.max(np.abs(got - want)) < 16  # 32 pieces per half-turn; ~4 units rms
    assert np.sqrt(np.mean((got - want) ** 2)) < 6
    assert np.array_equal(fp.sin_q14(phase + 2**31), ~got)  # the one's complement half-turn
    assert np.max(np.abs(got)) < fp.SIN_PEAK
    assert fp.SIN_LERP.shape == (fp.SIN_LERP_SIZE, 2)


def test_quantize_refuses_bad_parameters():
    B, b, C = _params()
    with pytest.raises(ValueError, match="NaN"):
        fp.quantize_navhd(np.where(B > 2, np.nan, B), b, C, np.full(8, 4.0))
    with pytest.raises(ValueError):
        fp.quantize_navhd(B[:62], b[:62], C[:, :62], np.full(8, 4.0))  # n % 4
    with pytest.raises(ValueError):
        fp.quantize_navhd(B, b, C, np.full(8, 0.0))  # max_range
    with pytest.raises(ValueError):
        fp.quantize_navhd(B, b, C, np.full(7, 4.0))
    with pytest.raises(ValueError, match="fit"):
        fp.quantize_navhd(B * 1e5, b, C, np.full(8, 4.0))
    with pytest.raises(ValueError, match="2 <= k"):
        fp.quantize_navhd(B, b, C[:1], np.full(8, 4.0))


def test_score_range_check_refuses_what_could_wrap():
    B, b, C = _params(n=64)
    model = fp.quantize_navhd(B, b, C, np.full(8, 4.0))
    fp.check_score_range(model)
    model.k_q = np.array([2**31 - 1000, 0, 0], dtype=np.int64).astype(np.int32)
    with pytest.raises(ValueError, match="int32"):
        fp.check_score_range(model)


def test_fixed_scores_track_centred_float_scores():
    B, b, C = _params(n=256)
    model = fp.quantize_navhd(B, b, C, np.full(8, 4.0))
    rng = np.random.default_rng(1)
    s = rng.uniform(0, 1, (500, 8))
    x = s @ B.T
    h = np.cos(x + b) * np.sin(x)
    want = h @ C.T
    want -= want.mean(axis=1, keepdims=True)
    scores, actions = fp.infer(model, np.round(s * 32767).astype(np.int16))
    got = fp.float_scores(model, scores)
    spread = np.ptp(want)
    assert np.max(np.abs(got - want)) < 0.02 * spread
    assert np.mean(actions == want.argmax(1)) > 0.97


def test_range_conversion_follows_rep117():
    mm = fp.ranges_to_mm(np.array([math.inf, -math.inf, math.nan, 1.2345, -2.0, 100.0]))
    assert mm.tolist() == [fp.RANGE_NO_ECHO, fp.RANGE_TOO_CLOSE, fp.RANGE_INVALID, 1235, 0,
                           fp.RANGE_MAX_MM]
    q = fp.normalize_q15(mm, np.full(6, 4000))
    assert q.tolist() == [32767, 0, 32767, (1235 << 15) // 4000, 0, 32767]


def test_decide_fail_safes():
    B, b, C = _params()
    model = fp.quantize_navhd(B, b, C, np.full(8, 4.0))
    assert fp.decide(model, [1.0] * 7)[1] == fp.REASON_MALFORMED
    assert fp.decide(model, [math.nan] * 3 + [1.0] * 5)[1] == fp.REASON_UNKNOWN
    action, reason, scores = fp.decide(model, [math.nan] * 2 + [1.0] * 6)
    assert reason == fp.REASON_GREEDY and not np.isnan(scores).any()


def test_dnn_int8_tracks_float():
    from navhd.models import build

    torch.manual_seed(0)
    net = build("dnn", d=8, k=4, hidden=(32, 16)).eval()
    with torch.no_grad():  # non-trivial batch norm statistics
        for m in net.layers:
            if isinstance(m, torch.nn.BatchNorm1d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 2.0)
    rng = np.random.default_rng(0)
    layers = pad_input_width(quantize_dnn(net, rng.uniform(0, 1, (256, 8))))
    s = rng.uniform(0, 1, (300, 8))
    with torch.no_grad():
        want = net(torch.from_numpy(s).float()).numpy()
    scores, actions = dnn_infer(layers, np.round(s * 32767).astype(np.int16))
    got = scores * layers[-1].acc_scale
    assert np.corrcoef(got.ravel(), want.ravel())[0, 1] > 0.99
    assert np.mean(actions == want.argmax(1)) > 0.85


def test_reacthd_fixed_tracks_float():
    rng = np.random.default_rng(0)
    B, b, M = rng.normal(0, 1, (64, 8)), rng.uniform(0, 2 * math.pi, 64), rng.normal(0, 1, (4, 64))
    fixed = quantize_reacthd(B, b, M)
    s = rng.uniform(0, 1, (200, 8))
    want = np.cos(s @ B.T + b) @ M.T
    scores, _ = reacthd_infer(fixed, np.round(s * 32767).astype(np.int16))
    assert np.max(np.abs(scores * fixed.score_scale - want)) < 0.05 * np.ptp(want)
