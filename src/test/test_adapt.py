"""On-board learning, the Python reference (navhd.export.adapt): what the C must match."""
from __future__ import annotations

import numpy as np
import pytest

from navhd.export import adapt
from navhd.export.adapt_golden import _model
from navhd.export.fixed_point import FixedPointNavHD, from_blob, infer, to_blob


def _with(model: FixedPointNavHD, c: np.ndarray, k: np.ndarray) -> FixedPointNavHD:
    return FixedPointNavHD(model.version, model.shift, model.score_scale, model.max_range_mm,
                           model.b_q, model.b_phase, c, k, model.fine_start, model.fine_shift)


def test_update_moves_scores_exactly_and_zero_sum():
    model, s = _model()
    h = adapt.state_hv(model, s[3])[0]
    before = infer(model, s[3])[0][0].astype(np.int64)
    c, k = adapt.update(model, model.c_q, model.k_q, h, up=3, down=1, rate=64, max_step=4)
    after = infer(_with(model, c, k), s[3])[0][0].astype(np.int64)
    # the scores change by exactly sum_i w_i dC_i f_i (K keeps the folded term exact)
    f = h - adapt.sin_b(model)
    full = lambda cq: np.vstack([cq.astype(np.int64), -cq.astype(np.int64).sum(0)])  # noqa: E731
    expected = (full(c) - full(model.c_q)) * model.c_weights() @ f
    assert np.array_equal(after - before, expected)
    assert after[3] > before[3] and after[1] < before[1]  # up towards h, down away from it
    assert (after - before).sum() == 0  # centred scores stay centred
    assert np.abs(c.astype(int) - model.c_q).max() <= 4  # the bounded step


def test_update_refusals():
    model, s = _model()
    h = adapt.state_hv(model, s[0])[0]
    for up, down, rate, step in ((1, 1, 16, 2), (4, 0, 16, 2), (0, 1, 16, 0), (0, 1, 16, 9),
                                 (0, 1, 256, 2)):
        with pytest.raises(adapt.AdaptRefused):
            adapt.update(model, model.c_q, model.k_q, h, up, down, rate, step)
    c, k = adapt.update(model, model.c_q, model.k_q, h, 0, 1, 0, 1)  # rate 0: no step
    assert np.array_equal(c, model.c_q) and np.array_equal(k, model.k_q)


def test_learner_labels_rewards_and_rollback():
    model, s = _model()
    ln = adapt.Learner(model, close_mm=300)
    a, _ = ln.decide((1, 0), s[2])
    assert not ln.label((1, 0), a)  # agreeing label: nothing to learn
    assert not ln.label((9, 0), (a + 1) % 4)  # no such decision
    assert ln.label((0, 0), (a + 1) % 4) and ln.updates == 1
    assert not ln.observe(1000) and ln.updates == 1  # one decision: nothing to reinforce yet
    ln.decide((2, 0), s[3])
    ln.observe(100)  # too close: the previous decision is reinforced away
    assert ln.updates == 2 and ln.reward_avg_q8 < 256
    for t in range(3, 200):
        ln.decide((t, 0), s[t % len(s)])
        if ln.observe(100):
            break
    assert ln.rolled_back and ln.mode == adapt.OFF and t >= adapt.WARMUP
    assert np.array_equal(ln.c_q, model.c_q) and np.array_equal(ln.k_q, model.k_q)


def test_adapted_blob_round_trip():
    model, s = _model()
    h = adapt.state_hv(model, s[4])[0]
    c, k = adapt.update(model, model.c_q, model.k_q, h, 2, 0, 100, 3)
    back = from_blob(adapt.adapted_blob(to_blob(model), c, k))
    assert np.array_equal(back.c_q, c) and np.array_equal(back.k_q, k)
    assert np.array_equal(back.b_q, model.b_q) and back.version == model.version
