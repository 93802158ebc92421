"""Early exit in the Python reference and the exporter (issue 16 part 1): the format 3 blob, the
rule as the firmware runs it, the exact rule's guarantee, and `export_model` fitting both rules
on a small shaped model (no trained checkpoint needed)."""
from __future__ import annotations

import struct
from dataclasses import replace

import numpy as np
import pytest
import torch

from navhd.export import early_exit as ee
from navhd.export import fixed_point as fp
from navhd.export.golden import early_models, random_float_navhd


def _one_by_one(model: fp.FixedPointNavHD, s: np.ndarray) -> tuple[list, list, list]:
    """The rule written out per frame, as infer.c's portable loop runs it."""
    h = fp.sin_features(model, s)
    out = ([], [], [])
    for x, hx in zip(s, h, strict=True):
        scores, action = fp.infer(model, x[None])
        dims = model.n
        for m, table in zip(model.early_exit.dims, model.early_exit.table, strict=True):
            acc = fp.checkpoint_acc(model, hx[None], int(m))[0]
            u = [int(fp._wrap32(a - o)) for a, o in zip(acc, table[: model.k], strict=True)]
            lead = max(range(model.k), key=lambda a: (u[a], -a))
            t = table[model.k:].reshape(model.k, model.k)[lead]
            if all(int(fp._wrap32(u[lead] - u[b])) > t[b] for b in range(model.k)):
                scores = fp.partial_scores(model, acc[None], int(m))
                action, dims = [lead], int(m)
                break
        out[0].append(np.asarray(scores).reshape(-1))
        out[1].append(int(np.asarray(action).reshape(-1)[0]))
        out[2].append(dims)
    return out


@pytest.mark.parametrize("index", [0, 1])
def test_infer_early_is_the_rule_frame_by_frame(index):
    _, model, s = early_models()[index]
    scores, actions, dims = fp.infer_early(model, s)
    want = _one_by_one(model, s)
    assert np.array_equal(scores, np.array(want[0])) and actions.tolist() == want[1]
    assert dims.tolist() == want[2] and len(set(want[2])) >= 3


def test_blob_round_trip_and_refusals():
    _, model, s = early_models()[0]
    blob = fp.to_blob(model)
    assert struct.unpack_from("<H", blob, 4)[0] == fp.BLOB_FORMAT_EARLY
    assert len(blob) == fp.blob_size(model.n, model.d, model.k, 2)
    back = fp.from_blob(blob)
    assert fp.to_blob(back) == blob
    assert all(np.array_equal(a, b) for a, b in zip(fp.infer_early(back, s),
                                                    fp.infer_early(model, s), strict=True))
    plain = fp.to_blob(replace(model, early_exit=None))  # format 2, as today
    assert struct.unpack_from("<H", plain, 4)[0] == fp.BLOB_FORMAT
    assert fp.from_blob(plain).early_exit is None
    at = fp.blob_size(model.n, model.d, model.k) - 4
    # count over EE_MAX or against the length, dims[0] off a block, dims[1] off a block or
    # not increasing
    for offset, value in ((at, 5), (at, 1), (at + 2, 1), (at + 4, 30), (at + 4, 16)):
        bad = bytearray(blob)
        bad[offset] = value
        bad[-4:] = struct.pack("<I", __import__("zlib").crc32(bytes(bad[:-4])))
        with pytest.raises(ValueError):
            fp.from_blob(bytes(bad))
    # the first format 3 layout (12 + 80 B a checkpoint) is refused by its length, by name
    old = bytearray(blob[:at]) + struct.pack("<BBH4H", 2, 2, 0, 32, 64, 0, 0) + bytes(160)
    old += struct.pack("<I", __import__("zlib").crc32(bytes(old)))
    with pytest.raises(ValueError, match="first early-exit layout"):
        fp.from_blob(bytes(old))
    # the blob leaves out T's diagonal and o_0: a table without them as to_table writes them
    # is refused
    table = np.array(model.early_exit.table)
    table[0, 0] = 1
    with pytest.raises(ValueError, match="o_0 must be 0"):
        fp.to_blob(replace(model, early_exit=fp.EarlyExit(fp.RULE_STAT, model.early_exit.dims,
                                                          table)))


def test_exact_rule_always_agrees_with_the_full_sum():
    rng = np.random.default_rng(3)
    B, b, C = random_float_navhd(rng, 128, 8, 4)
    C = C * np.exp(-np.arange(128) / 12.0)
    calib = rng.integers(0, 32768, size=(600, 8))
    for feedback in ("stretch", "global"):
        model = fp.quantize_navhd(B, b, C, np.full(8, 4.0), calibration_q15=calib,
                                  checkpoints=(16, 32, 48), feedback=feedback)
        model.early_exit = fp.EarlyExit(fp.RULE_EXACT, np.array([16, 32, 48]),
                                        np.array(ee.exact_tables(model, (16, 32, 48))))
        s = rng.integers(0, 32768, size=(2000, 8))
        _, actions, dims = fp.infer_early(model, s)
        assert np.array_equal(actions, fp.infer(model, s)[1])
        assert (dims < 128).mean() > 0.5  # and it does stop early on a faded model


def test_model_order_and_fine_suffix():
    rng = np.random.default_rng(4)
    B, b, C = random_float_navhd(rng, 64, 8, 4)
    C = C * np.exp(-np.arange(64) / 8.0)
    model = fp.quantize_navhd(B, b, C, np.full(8, 4.0), checkpoints=(16,))
    want = np.rint(B / np.pi * 2.0 ** (17 - model.shift)).astype(np.int16)
    assert np.array_equal(model.b_q, want)  # the model's own order, no reordering
    assert 16 <= model.fine_start < 64  # the faded tail is fine from the checkpoint on
    with pytest.raises(ValueError):
        fp.quantize_navhd(B, b, C, np.full(8, 4.0), checkpoints=(18,))


def test_export_fits_both_rules_on_a_shaped_model(tmp_path):
    from navhd.export.exporter import export_model
    from navhd.models.navhd import NavHD

    torch.manual_seed(0)
    model = NavHD(n=64, d=8, k=4, advantage_tau=8.0)
    with torch.no_grad():
        model.C.mul_(20.0)
    assert model.shaped

    def frames(_model, _layout, count, seed):
        return np.random.default_rng(seed).uniform(0.05, 4.5, size=(count, 8))

    report = export_model(model, "navhd", None, tmp_path, 3, "test", frames=frames,
                          observations=600, early_exit="stat", checkpoints=(16, 32))
    blob = (tmp_path / "navhd_model.bin").read_bytes()
    fixed = fp.from_blob(blob)
    assert fixed.early_exit is not None and fixed.early_exit.rule == fp.RULE_STAT
    assert report.early_exit["stat"]["checkpoints"] == fixed.early_exit.dims.tolist()
    assert report.early_exit["exact"]["held_out"]["agreement"] == 1.0
    assert report.early_exit["stat"]["calibration"]["agreement"] >= ee.CALIBRATION_TARGET
    # the scores the blob holds are the folded model's (C = the envelope's action memory)
    folded = model.folded()
    obs = torch.rand(5, 8)
    assert torch.allclose(model(obs), folded(obs), atol=1e-5)
