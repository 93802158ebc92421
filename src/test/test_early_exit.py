"""Early termination in the fixed-point reference (navhd.export.early_exit, blob format 3): the
exact rule never changes the action, the statistical one stops more, the blob carries both, and
sections the firmware could not follow are refused."""
from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from navhd.export import early_exit as ee
from navhd.export import fixed_point as fp
from navhd.export.golden import golden_early


@pytest.fixture(scope="module")
def early_model() -> fp.FixedPointNavHD:
    return golden_early()[0]


@pytest.fixture(scope="module")
def inputs() -> np.ndarray:
    return np.random.default_rng(5).integers(0, 32768, size=(3000, 8)).astype(np.int16)


def test_exact_rule_keeps_every_action_and_stops(early_model, inputs) -> None:
    full, actions = fp.infer(early_model, inputs)
    _, got, dims = ee.infer_early(early_model, inputs, ee.RULE_EXACT)
    assert np.array_equal(got, actions)  # the bound: never a different action
    assert (dims < early_model.n).mean() > 0.1  # and it does stop on this fading C
    none_scores, none_actions, none_dims = ee.infer_early(early_model, inputs, ee.RULE_NONE)
    assert np.array_equal(none_scores, full) and np.all(none_dims == early_model.n)


def test_statistical_rule_stops_at_every_checkpoint(early_model, inputs) -> None:
    _, actions = fp.infer(early_model, inputs)
    _, stat, stat_dims = ee.infer_early(early_model, inputs, ee.RULE_STAT)
    assert {32, 64, 256} <= set(np.unique(stat_dims).tolist())
    # z = 1 on a model not trained on prefixes: still mostly right
    assert float(np.mean(stat == actions)) >= 0.8


def test_thresholds_follow_their_definitions(early_model) -> None:
    et = early_model.early
    c = early_model.full_c()
    for j, m in enumerate(et.dims):
        tail = np.abs(c[:, None, m:] - c[None, :, m:]).sum(axis=2)
        assert et.exact[j] == tail.max() * fp.SIN_PEAK
    # the exact bound shrinks as fewer dimensions remain
    assert np.all(np.diff(et.exact) < 0)


def test_blob_round_trip_and_version(early_model) -> None:
    blob = fp.to_blob(early_model)
    assert struct.unpack_from("<H", blob, 4)[0] == fp.BLOB_FORMAT_EARLY
    assert len(blob) == fp.blob_size(256, 8, 4) + fp.early_section_size(3, 4)
    back = fp.from_blob(blob)
    for name in ("dims", "exact", "stat", "prefix_k"):
        assert np.array_equal(getattr(back.early, name), getattr(early_model.early, name))
    assert back.early.rule == ee.RULE_STAT
    plain = fp.to_blob(fp.FixedPointNavHD(**{**early_model.__dict__, "early": None}))
    assert struct.unpack_from("<H", plain, 4)[0] == fp.BLOB_FORMAT  # no section: format 2


def _patched(blob: bytes, offset: int, value: int) -> bytes:
    b = bytearray(blob)
    b[offset] = value
    b[-4:] = struct.pack("<I", zlib.crc32(bytes(b[:-4])))
    return bytes(b)


@pytest.mark.parametrize(("where", "value", "match"), [
    (0, 0, "bytes"), (0, 5, "bytes"), (1, 3, "rule"), (2, 30, "step"),
    (2, 64, "step"),
])
def test_bad_sections_refused(early_model, where: int, value: int, match: str) -> None:
    blob = fp.to_blob(early_model)
    section = fp.blob_size(256, 8, 4) - 4
    with pytest.raises(ValueError, match=match):
        fp.from_blob(_patched(blob, section + where, value))
    with pytest.raises(ValueError, match="format 4"):
        fp.from_blob(_patched(blob, 4, 4))


def test_attach_refuses_what_the_firmware_cannot_run(early_model) -> None:
    cal = np.zeros((8, 8), np.int16)
    base = fp.FixedPointNavHD(**{**early_model.__dict__, "early": None})
    for dims in [(32, 96), (30,), (), (32, 64, 96, 128, 160), (32, 64, 96, 128, 160)[:1] * 2]:
        with pytest.raises(ValueError):
            ee.attach(base, dims, cal)
    with pytest.raises(ValueError, match="rule"):
        ee.attach(base, (32,), cal, rule="maybe")


def test_decide_stops_early_like_the_firmware(early_model, inputs) -> None:
    ranges = (inputs[:20].astype(np.float32) / 32767 * 4.0)
    for r in ranges:
        action, _, scores = fp.decide(early_model, list(r))
        s_q15 = fp.observe_q15(r, early_model)
        want_scores, want_action, _ = ee.infer_early(early_model, s_q15)
        assert action == int(want_action[0])
        assert np.array_equal(scores, fp.float_scores(early_model, want_scores[0]))
