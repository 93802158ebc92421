"""FrameGuard, TroubleLog and StaleWatch: the policy node's fail-safe logic, without ROS."""

import math

import numpy as np
import pytest

from navhd.failsafe import FrameGuard, Reading, Reason, StaleWatch, TroubleLog, judge_readings
from navhd.layout import default_layout

LAYOUT = default_layout()
MAX = LAYOUT.as_arrays()["max_range"]


def test_clean_frame_normalizes_like_the_simulator():
    ranges = np.linspace(0.5, 3.0, len(LAYOUT))
    verdict = FrameGuard(LAYOUT).check(ranges)
    assert verdict.reason is Reason.GREEDY
    np.testing.assert_allclose(verdict.obs, ranges / MAX, rtol=1e-6)


def test_rep117_infinities_are_far_and_too_close():
    ranges = np.full(len(LAYOUT), 1.0)
    ranges[0], ranges[1] = math.inf, -math.inf
    verdict = FrameGuard(LAYOUT).check(ranges)
    assert verdict.reason is Reason.GREEDY
    assert verdict.obs[0] == 1.0 and verdict.obs[1] == 0.0


@pytest.mark.parametrize("length", [0, 7, 9, 128])
def test_wrong_length_is_malformed(length):
    verdict = FrameGuard(LAYOUT).check(np.ones(length))
    assert verdict.obs is None and verdict.reason is Reason.MALFORMED
    assert str(len(LAYOUT)) in verdict.detail


def test_layout_version_mismatch_is_malformed():
    verdict = FrameGuard(LAYOUT).check(np.ones(len(LAYOUT)), layout_version=LAYOUT.version + 1)
    assert verdict.reason is Reason.MALFORMED


def test_non_numbers_are_malformed():
    assert FrameGuard(LAYOUT).check(["a"] * len(LAYOUT)).reason is Reason.MALFORMED


def test_few_unknown_sensors_hold_their_last_value_then_turn_cautious():
    guard = FrameGuard(LAYOUT, max_unknown=2, hold_frames=2)
    good = np.full(len(LAYOUT), 2.0)
    guard.check(good)
    bad = good.copy()
    bad[3] = math.nan
    bad[4] = 100.0  # finite but beyond max_range: not a valid reading
    for _ in range(2):
        verdict = guard.check(bad)
        assert verdict.reason is Reason.GREEDY and verdict.unknown == 2
        assert verdict.obs[3] == pytest.approx(2.0 / MAX[3])
    verdict = guard.check(bad)
    assert verdict.obs[3] == 0.0 and verdict.obs[4] == 0.0
    assert np.isfinite(verdict.obs).all()


def test_too_many_unknown_sensors_stop():
    ranges = np.full(len(LAYOUT), math.nan)
    verdict = FrameGuard(LAYOUT, max_unknown=2).check(ranges)
    assert verdict.obs is None and verdict.reason is Reason.UNKNOWN and verdict.unknown == 8


def test_each_reading_is_judged_by_rep117_and_the_limits():
    lo, hi = LAYOUT.sensors[0].min_range, LAYOUT.sensors[0].max_range
    flt_max = float(np.finfo(np.float32).max)
    table = [
        (1.0, Reading.VALID), (lo, Reading.VALID), (hi + 0.005, Reading.VALID),  # tolerance
        (math.inf, Reading.NO_ECHO), (-math.inf, Reading.TOO_CLOSE), (math.nan, Reading.NAN),
        (10.0, Reading.OUT_OF_RANGE), (1e30, Reading.OUT_OF_RANGE),
        (flt_max, Reading.OUT_OF_RANGE), (-1.0, Reading.OUT_OF_RANGE),
        (lo - 0.02, Reading.OUT_OF_RANGE),
    ]
    values = np.array([v for v, _k in table])
    kinds = judge_readings(values, np.full(len(table), lo), np.full(len(table), hi))
    assert [Reading(k) for k in kinds] == [k for _v, k in table]
    assert [Reading(k).unknown for k in kinds] == [k >= Reading.NAN for _v, k in table]


def test_a_batch_of_frames_is_checked_as_one_frame_after_another():
    """check_frames (what training uses) == check per frame (what the policy does), state too."""
    rng = np.random.default_rng(0)
    specials = np.array([math.nan, math.inf, -math.inf, 10.0, -1.0, 0.05])
    frames = rng.uniform(0.2, 6.0, (400, len(LAYOUT)))
    mask = rng.random(frames.shape) < 0.2
    frames[mask] = rng.choice(specials, mask.sum())
    one, batch = FrameGuard(LAYOUT, hold_frames=3), FrameGuard(LAYOUT, hold_frames=3)
    verdicts = [one.check(f) for f in frames[:250]]
    obs, readings = batch.check_frames(frames[:250])
    for k, v in enumerate(verdicts):
        if v.obs is None:
            assert np.isnan(obs[k]).all() and v.reason is Reason.UNKNOWN
        else:
            np.testing.assert_array_equal(obs[k], v.obs)
        np.testing.assert_array_equal(readings[k], v.readings)
    assert any(v.obs is None for v in verdicts) and any(v.unknown for v in verdicts if v.obs
                                                          is not None)
    # The state carries over: the rest, one by one and as a batch, still agree.
    rest = [one.check(f).obs for f in frames[250:]]
    tail, _r = batch.check_frames(frames[250:])
    for k, o in enumerate(rest):
        np.testing.assert_array_equal(tail[k], np.full(len(LAYOUT), np.nan) if o is None else o)


def test_trouble_is_logged_once_per_episode():
    log = TroubleLog()
    lines = [
        log.report(r, "why")
        for r in [
            Reason.GREEDY,
            Reason.STALE,
            Reason.STALE,
            Reason.STALE,
            Reason.UNKNOWN,
            Reason.UNKNOWN,
            Reason.GREEDY,
            Reason.EXPLORE,
            Reason.STALE,
        ]
    ]
    said = [line for line in lines if line]
    assert len(said) == 4 and log.episodes == 3
    assert "stale" in said[0] and "unknown" in said[1] and "usable again" in said[2]


def test_stale_watch():
    watch = StaleWatch(timeout=0.5)
    assert watch.stale(0.0)
    watch.frame(10.0)
    assert not watch.stale(10.4) and watch.stale(10.6)


def test_reason_names_match_the_action_message():
    action = pytest.importorskip("navhd_msgs.msg").Action
    for reason in Reason:
        assert hasattr(action, f"REASON_{reason.name}"), reason
