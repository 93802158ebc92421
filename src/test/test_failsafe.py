"""FrameGuard, TroubleLog and StaleWatch: the policy node's fail-safe logic, without ROS."""

import math

import numpy as np
import pytest

from navhd.failsafe import FrameGuard, Reason, StaleWatch, TroubleLog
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
