"""The statistics behind every headline number of docs/RESULTS.md.

A number is reported as its n, its mean and a 95% percentile-bootstrap confidence interval; a
model is compared against each baseline with Welch's t-test (unequal variances) and the
Mann-Whitney U test (no normality assumed), both two-sided. The bootstrap is seeded, so the same
values give the same interval, which is what lets `navhd report` regenerate byte for byte.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats as sps

RESAMPLES = 10_000
LEVEL = 0.95
BOOTSTRAP_SEED = 0
# Resample means are computed this many resamples at a time, so a large sample does not need a
# (resamples x n) index array all at once.
_CHUNK = 1_000


@dataclass(frozen=True)
class Summary:
    """n, mean and confidence interval of one sample (NaN where undefined: n = 0, or n = 1 for
    the interval)."""

    n: int
    mean: float
    lo: float
    hi: float


@dataclass(frozen=True)
class Comparison:
    """A model's sample against one baseline's: both summaries and the two-sided p-values."""

    model: str
    baseline: str
    ours: Summary
    theirs: Summary
    welch_p: float
    mann_whitney_p: float


def _as_sample(values: Sequence[float] | np.ndarray) -> np.ndarray:
    x = np.asarray(values, dtype=float).ravel()
    if not np.all(np.isfinite(x)):
        raise ValueError(f"sample holds non-finite values: {x[~np.isfinite(x)][:5].tolist()}")
    return x


def _resample_means(x: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """The means of `count` resamples of x with replacement, each of x's size."""
    return x[rng.integers(0, x.size, size=(count, x.size))].mean(axis=1)


def bootstrap_ci(values: Sequence[float] | np.ndarray, *, resamples: int = RESAMPLES,
                 level: float = LEVEL, seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean.

    Args:
        values: the sample (finite numbers).
        resamples: how many resamples with replacement, each of the sample's size.
        level: the interval's coverage, in (0, 1).
        seed: the generator's seed; the same sample and seed give the same interval.

    Returns (lo, hi); (NaN, NaN) for fewer than two values, where resampling says nothing.
    """
    x = _as_sample(values)
    if resamples < 1:
        raise ValueError(f"resamples must be >= 1, got {resamples}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    if x.size < 2:
        return math.nan, math.nan
    rng = np.random.Generator(np.random.PCG64(seed))
    means = np.empty(resamples)
    for start in range(0, resamples, _CHUNK):
        stop = min(start + _CHUNK, resamples)
        means[start:stop] = _resample_means(x, stop - start, rng)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def summarize(values: Sequence[float] | np.ndarray, *, resamples: int = RESAMPLES,
              level: float = LEVEL, seed: int = BOOTSTRAP_SEED) -> Summary:
    """n, mean and the bootstrap interval of the mean (see `bootstrap_ci`)."""
    x = _as_sample(values)
    mean = float(x.mean()) if x.size else math.nan
    lo, hi = bootstrap_ci(x, resamples=resamples, level=level, seed=seed)
    return Summary(n=int(x.size), mean=mean, lo=lo, hi=hi)


def ratio_ci(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray, *,
             resamples: int = RESAMPLES, level: float = LEVEL,
             seed: int = BOOTSTRAP_SEED) -> tuple[float, float, float]:
    """mean(a) / mean(b) and its percentile bootstrap interval, each sample resampled on its
    own (a model's seeds against a reference's: "within 5% of" is a question about this ratio).

    Returns (ratio, lo, hi); the interval is (NaN, NaN) when either sample has fewer than two
    values, and everything is NaN when mean(b) is not positive (no ratio to speak of).
    """
    x, y = _as_sample(a), _as_sample(b)
    if not x.size or not y.size or y.mean() <= 0:
        return math.nan, math.nan, math.nan
    ratio = float(x.mean() / y.mean())
    if x.size < 2 or y.size < 2:
        return ratio, math.nan, math.nan
    rng = np.random.Generator(np.random.PCG64(seed))
    ratios = np.empty(resamples)
    for start in range(0, resamples, _CHUNK):
        stop = min(start + _CHUNK, resamples)
        mx = _resample_means(x, stop - start, rng)
        my = _resample_means(y, stop - start, rng)
        ratios[start:stop] = mx / np.where(my > 0, my, np.nan)
    alpha = (1.0 - level) / 2.0
    lo, hi = np.nanquantile(ratios, [alpha, 1.0 - alpha])
    return ratio, float(lo), float(hi)


def welch_p(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> float:
    """Two-sided p-value of Welch's t-test (means differ, variances not assumed equal).

    NaN when either sample has fewer than two values or both have zero variance.
    """
    x, y = _as_sample(a), _as_sample(b)
    if x.size < 2 or y.size < 2 or (np.ptp(x) == 0 and np.ptp(y) == 0):
        return math.nan
    return float(sps.ttest_ind(x, y, equal_var=False).pvalue)


def mann_whitney_p(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> float:
    """Two-sided p-value of the Mann-Whitney U test (scipy's "auto" method: exact for small
    samples without ties, the normal approximation with tie correction otherwise).

    NaN when either sample has fewer than two values (as for Welch: one value is no sample) or
    every value of both is the same (no ranking).
    """
    x, y = _as_sample(a), _as_sample(b)
    if x.size < 2 or y.size < 2 or np.ptp(np.concatenate([x, y])) == 0:
        return math.nan
    return float(sps.mannwhitneyu(x, y, alternative="two-sided").pvalue)


def compare(samples: Mapping[str, Sequence[float] | np.ndarray], model: str,
            baselines: Sequence[str] | None = None, *, resamples: int = RESAMPLES,
            seed: int = BOOTSTRAP_SEED) -> list[Comparison]:
    """`model`'s sample against each baseline's.

    Args:
        samples: group name -> its values (e.g. per-seed final rewards).
        model: the group compared (e.g. "navhd").
        baselines: the groups it is compared against, in this order; default: every other group
            of `samples`, sorted by name.

    Returns one Comparison per baseline.
    """
    if model not in samples:
        raise KeyError(f"no sample for {model!r}; have: {', '.join(sorted(samples))}")
    others = sorted(k for k in samples if k != model) if baselines is None else list(baselines)
    missing = [b for b in others if b not in samples]
    if missing:
        raise KeyError(f"no sample for baseline(s) {missing}; have: {', '.join(sorted(samples))}")
    ours = summarize(samples[model], resamples=resamples, seed=seed)
    out = []
    for name in others:
        out.append(Comparison(
            model=model, baseline=name, ours=ours,
            theirs=summarize(samples[name], resamples=resamples, seed=seed),
            welch_p=welch_p(samples[model], samples[name]),
            mann_whitney_p=mann_whitney_p(samples[model], samples[name]),
        ))
    return out
