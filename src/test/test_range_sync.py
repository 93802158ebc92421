import numpy as np

from navhd.range_sync import RangeSync


def test_emits_once_per_complete_set():
    sync = RangeSync(["a", "b", "c"], window=0.1)
    assert sync.add("a", 1.00, 1.0) is None
    assert sync.add("b", 1.02, 2.0) is None
    stamp, ranges = sync.add("c", 1.04, 3.0)
    assert stamp == 1.04 and ranges.tolist() == [1.0, 2.0, 3.0]
    # a newer reading from one sensor alone does not make a new frame
    assert sync.add("a", 1.20, 1.5) is None
    assert sync.add("b", 1.22, 2.5) is None
    stamp, ranges = sync.add("c", 1.24, 3.5)
    assert ranges.tolist() == [1.5, 2.5, 3.5]


def test_readings_too_far_apart_do_not_make_a_frame():
    sync = RangeSync(["a", "b"], window=0.05)
    sync.add("a", 1.0, 1.0)
    assert sync.add("b", 1.2, 1.0) is None
    out = sync.add("a", 1.21, np.inf)
    assert out is not None and out[1][0] == np.inf


def test_unknown_frame_ids_are_counted():
    sync = RangeSync(["a"], window=0.1)
    assert sync.add("zzz", 1.0, 1.0) is None
    assert sync.unknown_frames == 1


def test_one_set_stamped_in_the_future_cannot_silence_later_genuine_frames():
    # the attack: a complete set stamped 2^31-1 s
    unguarded = RangeSync(["a", "b"], window=0.1)
    unguarded.add("a", 2.0**31 - 1, 1.0)
    assert unguarded.add("b", 2.0**31 - 1, 1.0) is not None
    unguarded.add("a", 100.0, 1.0)
    assert unguarded.add("b", 100.01, 1.0) is None  # poisoned: no genuine frame ever again

    sync = RangeSync(["a", "b"], window=0.1, tolerance=1.0)
    assert sync.add("a", 2.0**31 - 1, 1.0, now=100.0) is None
    assert sync.add("b", 2.0**31 - 1, 1.0, now=100.0) is None
    assert sync.bad_stamps == 2
    sync.add("a", 100.0, 1.0, now=100.0)
    assert sync.add("b", 100.01, 2.0, now=100.02) is not None


def test_stamps_from_1970_or_not_finite_are_dropped_and_counted():
    sync = RangeSync(["a"], window=0.1, tolerance=1.0)
    assert sync.add("a", 0.0, 1.0, now=1.8e9) is None
    assert sync.add("a", float("nan"), 1.0, now=1.8e9) is None
    assert sync.bad_stamps == 2
    assert sync.add("a", 1.8e9 - 0.5, 1.0, now=1.8e9) is not None
