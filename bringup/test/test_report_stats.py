"""The report's statistics against values known independently of the code under test."""
import math

import numpy as np
import pytest
from navhd_bringup.experiments import stats
from scipy import stats as sps

# Welch's t-test, Wikipedia's first worked example: t = -2.46, df = 24.99, p = 0.021.
A1 = [27.5, 21.0, 19.0, 23.6, 17.0, 17.9, 16.9, 20.1, 21.9, 22.6, 23.1, 19.6, 19.0, 21.7, 21.4]
A2 = [27.1, 22.0, 20.8, 23.4, 23.4, 23.5, 25.8, 22.0, 24.8, 20.2, 21.9, 22.1, 22.9, 20.5, 24.4]


def test_welch_matches_the_published_example_and_the_formula():
    p = stats.welch_p(A1, A2)
    assert p == pytest.approx(0.021, abs=0.0005)
    # the Welch-Satterthwaite statistic and degrees of freedom written out by hand
    a, b = np.array(A1), np.array(A2)
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    t = (a.mean() - b.mean()) / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    assert t == pytest.approx(-2.46, abs=0.005) and df == pytest.approx(24.99, abs=0.01)
    assert p == pytest.approx(2 * sps.t.sf(abs(t), df), rel=1e-9)
    assert stats.welch_p(A2, A1) == pytest.approx(p)


def test_mann_whitney_exact_p_is_the_counting_probability():
    # completely separated samples: only 2 of the C(n+m, n) orderings are this extreme
    assert stats.mann_whitney_p([1, 2, 3], [4, 5, 6]) == pytest.approx(2 / math.comb(6, 3))
    assert stats.mann_whitney_p([6, 7, 8, 9, 10], [1, 2, 3, 4, 5]) == pytest.approx(
        2 / math.comb(10, 5))
    # interleaved samples: no evidence of a shift
    assert stats.mann_whitney_p([1, 3, 5, 7], [2, 4, 6, 8]) > 0.5


def test_bootstrap_of_two_points_spans_them():
    # resample means of [0, 1] are 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4
    assert stats.bootstrap_ci([0.0, 1.0]) == (0.0, 1.0)
    assert stats.bootstrap_ci([3.0, 3.0, 3.0]) == (3.0, 3.0)


def test_bootstrap_is_seeded_and_the_seed_matters():
    x = np.random.default_rng(4).normal(size=20)
    assert stats.bootstrap_ci(x, seed=1) == stats.bootstrap_ci(x, seed=1)
    assert stats.bootstrap_ci(x, seed=1) != stats.bootstrap_ci(x, seed=2)


def test_bootstrap_interval_covers_the_true_mean_about_95_percent():
    rng = np.random.default_rng(11)
    trials = 300
    covered = 0
    for i in range(trials):
        x = rng.normal(loc=5.0, scale=2.0, size=30)
        lo, hi = stats.bootstrap_ci(x, resamples=2000, seed=i)
        covered += lo <= 5.0 <= hi
    # the percentile bootstrap undercovers slightly at n = 30 (about 93-94%)
    assert 0.89 <= covered / trials <= 0.98


def test_bootstrap_width_agrees_with_the_normal_interval_for_a_large_sample():
    x = np.random.default_rng(3).normal(size=400)
    lo, hi = stats.bootstrap_ci(x)
    half = 1.96 * x.std(ddof=1) / math.sqrt(x.size)
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.08)
    assert lo < x.mean() < hi


def test_degenerate_samples_give_nan_not_errors():
    assert stats.summarize([]).n == 0 and math.isnan(stats.summarize([]).mean)
    one = stats.summarize([2.0])
    assert one.mean == 2.0 and math.isnan(one.lo) and math.isnan(one.hi)
    assert math.isnan(stats.welch_p([1.0], [2.0, 3.0]))
    assert math.isnan(stats.welch_p([1.0, 1.0], [1.0, 1.0]))
    assert math.isnan(stats.mann_whitney_p([1.0, 1.0], [1.0, 1.0]))
    assert math.isnan(stats.mann_whitney_p([1.0], [2.0, 3.0]))


def test_bad_input_is_refused_clearly():
    with pytest.raises(ValueError, match="non-finite"):
        stats.summarize([1.0, float("nan")])
    with pytest.raises(ValueError, match="level"):
        stats.bootstrap_ci([1.0, 2.0], level=1.5)
    with pytest.raises(KeyError, match="ldc"):
        stats.compare({"navhd": [1.0, 2.0]}, "navhd", ["ldc"])


def test_compare_gives_one_row_per_baseline_in_order():
    samples = {"navhd": [10.0, 11.0, 12.0, 13.0, 14.0], "dnn": [1.0, 2.0, 3.0, 4.0, 5.0],
               "reacthd": [9.0, 11.0, 12.0, 14.0, 13.0]}
    rows = stats.compare(samples, "navhd")
    assert [r.baseline for r in rows] == ["dnn", "reacthd"]
    dnn, react = rows
    assert dnn.ours.n == 5 and dnn.ours.mean == 12.0 and dnn.theirs.mean == 3.0
    assert dnn.ours.lo < 12.0 < dnn.ours.hi
    assert dnn.welch_p < 0.001 and dnn.mann_whitney_p == pytest.approx(2 / math.comb(10, 5))
    assert react.welch_p > 0.5 and react.mann_whitney_p > 0.5


def test_ratio_ci_is_the_ratio_of_means_with_a_seeded_interval_around_it():
    a, b = [5.0, 6.0, 7.0, 6.5], [6.0, 6.2, 5.8, 6.4]
    r, lo, hi = stats.ratio_ci(a, b)
    assert r == pytest.approx(np.mean(a) / np.mean(b))
    assert lo < r < hi and (lo, hi) == stats.ratio_ci(a, b)[1:]  # the same seed, the same CI
    assert stats.ratio_ci(a, [x * 2 for x in a])[0] == pytest.approx(0.5)
    wide = stats.ratio_ci([1.0, 11.0, 2.0, 10.0], b)
    assert wide[2] - wide[1] > hi - lo  # more spread, a wider interval
    assert math.isnan(stats.ratio_ci([1.0], b)[1]) and stats.ratio_ci([1.0], [2.0])[0] == 0.5
    assert all(math.isnan(x) for x in stats.ratio_ci(a, [0.0, 0.0]))
