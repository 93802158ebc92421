"""Early exit for `navhd export` (issue 16 part 1): the thresholds of a format 3 blob's
checkpoints (`fixed_point.EarlyExit`, firmware/include/navhd/model.h), fitted for one of two rules
and a checkpoint set chosen on calibration frames.

Both rules are written as thresholds T^P[L][b] on the partial scores' differences P_L - P_b
(P_a: the scores known after m dimensions, `fixed_point.partial_scores`), stop iff
P_L - P_b > T^P[L][b] for every b, and then turned into the firmware's table on its raw
accumulators (`to_table`, exactly equivalent).

- exact: T^P[L][b] = SIN_PEAK * sum_{j >= m} |C_Lj - C_bj| (full C in fine steps, the implied row
  included): what the later dimensions can move the difference by, whatever the input. A stop is
  then always the full sum's argmax.
- statistical (as bench/probe_early_exit.py): the full scores estimated as (1 + alpha) P + mu
  (a least-squares scalar and a per-action mean on calibration frames), sigma[L][b] the rms of
  the estimate's error on the difference; stop when every estimated margin of L exceeds
  z sigma[L][b]: T^P = max(0, (z sigma - mu_L + mu_b) / (1 + alpha)) (>= 0, so a stop's leader is
  the partial scores' argmax). z is the smallest of a grid whose decisions agree with the full
  fixed-point argmax on >= `target` of the calibration frames (only those).

The checkpoint set is the one of `subsets(...)` with the fewest instructions on the calibration
frames by the cost model below (unicorn counts of the firmware, bench/bench_firmware.py), among
those whose worst case (every checkpoint tested, then the full sum) stays within
`WORST_FACTOR` of the full path. Each set is quantized on its own (`quantize_navhd(checkpoints=)`:
the model's order, error feedback inside each stretch).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from navhd.export import fixed_point as fp

RULES = {"none": fp.RULE_NONE, "exact": fp.RULE_EXACT, "stat": fp.RULE_STAT}
TARGET_AGREEMENT = 0.995
# z is set on the calibration frames only; above the target there, since the held-out agreement
# of a z set at 99.5% came out at 99.2-99.6%, and at 99.7% at 99.45-99.7% (adv16 seeds 0, 1)
CALIBRATION_TARGET = 0.998
# error feedback per rule (fixed_point.quantize_navhd): the exact rule needs faithful prefixes
FEEDBACK = {"exact": "stretch", "stat": "global"}
CANDIDATES = (16, 32, 48, 64, 96, 128)
MAX_CHECKPOINTS = 2
Z_GRID = np.concatenate([np.arange(0.0, 3.0, 0.02), np.arange(3.0, 12.0, 0.1)])
# navhd_infer instructions under unicorn (nrf52833 bench image, d = 8, k = 4; measured by
# bench/bench_firmware.py, 2026-12-16): the full path; an early-exit model's stop after m
# dimensions costs STOP_FIXED + PER_DIM m + PER_CHECKPOINT x checkpoints tested, its full sum
# FULL_PATH + EE_FULL_EXTRA + PER_CHECKPOINT x checkpoints (these only rank checkpoint sets).
FULL_PATH = 5267
PER_DIM = 19.75
STOP_FIXED = 121.0
PER_CHECKPOINT = 93.0
EE_FULL_EXTRA = 11.0  # measured: -11 with 2 checkpoints, +11 with one (the larger kept)
WORST_FACTOR = 1.03
INT32_MIN = -(2**31)


def estimate(dims: np.ndarray, tested: np.ndarray, n: int) -> np.ndarray:
    """Instructions per frame by the cost model (no checkpoint: the full path)."""
    full = FULL_PATH * n / 256 + np.where(tested == 0, 0.0, EE_FULL_EXTRA)
    return np.where(dims == n, full + PER_CHECKPOINT * tested,
                    STOP_FIXED + PER_DIM * dims + PER_CHECKPOINT * tested)


def full_k(model: fp.FixedPointNavHD) -> np.ndarray:
    k = model.k_q.astype(np.int64)
    return np.concatenate([k, [-int(k.sum())]])


def to_table(model: fp.FixedPointNavHD, m: int, t_p: np.ndarray) -> np.ndarray:
    """The firmware's row (o[k], T[k][k]) for thresholds t_p [k, k] on P differences (float or
    int; +inf: never). With acc in units of 2^sc, P_a = 2^sc acc_a - K_a, u = acc - o and
    E = 2^sc (o_L - o_b) - (K_L - K_b): P_L - P_b > t  <=>  u_L - u_b > floor((t - E) / 2^sc)
    (u integer), so the stops are exactly the rule's. Only o's differences matter (u's argmax
    and differences), so o_0 is made 0 and the blob leaves it out."""
    sc = fp.checkpoint_shift(model, m)
    kf = full_k(model)
    o = np.rint(kf / (1 << sc)).astype(np.int64)  # u's argmax is then P's, but for rounding
    o -= o[0]
    e = (1 << sc) * (o[:, None] - o[None, :]) - (kf[:, None] - kf[None, :])
    with np.errstate(invalid="ignore"):
        t = np.floor((np.asarray(t_p, dtype=np.float64) - e) / (1 << sc))
    # the firmware compares u_L - u_b in int32: keep every u within +-2^30, whatever the input
    c = np.abs(model.full_c()[:, :m]).sum(axis=1) * fp.SIN_PEAK / (1 << sc)
    if np.any(2 * (c + np.abs(o)) >= 2**31):
        raise ValueError(f"checkpoint {m}: partial sums too large for int32 differences")
    t = np.where(np.isnan(t), fp.INT32_MAX, np.clip(t, INT32_MIN + 1, fp.INT32_MAX))
    t = t.astype(np.int64)
    np.fill_diagonal(t, INT32_MIN)
    return np.concatenate([o, t.reshape(-1)]).astype(np.int64)


def exact_thresholds(model: fp.FixedPointNavHD, m: int) -> np.ndarray:
    """[k, k] int: SIN_PEAK * sum_{j >= m} |C_Lj - C_bj|."""
    tail = model.full_c()[:, m:]
    return fp.SIN_PEAK * np.abs(tail[:, None, :] - tail[None, :, :]).sum(axis=2)


@dataclass
class StatFit:
    """The statistical rule's estimate at one checkpoint (see the module docstring)."""

    alpha: float
    mu: np.ndarray
    sigma: np.ndarray

    @classmethod
    def fit(cls, partial: np.ndarray, full: np.ndarray) -> StatFit:
        P, F = partial.astype(np.float64), full.astype(np.float64)
        Pc, tail = P - P.mean(axis=0), F - P
        tail_c = tail - tail.mean(axis=0)
        alpha = max(float(np.vdot(Pc, tail_c) / max(np.vdot(Pc, Pc), 1e-30)), -0.9)
        mu = (tail - alpha * P).mean(axis=0)
        resid = F - ((1 + alpha) * P + mu)
        diff = resid[:, :, None] - resid[:, None, :]
        return cls(alpha, mu, np.sqrt(np.mean(diff**2, axis=0)) + 1e-9)

    def thresholds(self, z: float) -> np.ndarray:
        t = (z * self.sigma - self.mu[:, None] + self.mu[None, :]) / (1 + self.alpha)
        return np.maximum(t, 0.0)


@dataclass
class Frames:
    """A model's fixed-point view of some frames: features, full result, and per checkpoint
    the accumulators and partial scores."""

    model: fp.FixedPointNavHD
    h: np.ndarray
    full_scores: np.ndarray
    full_action: np.ndarray
    acc: dict[int, np.ndarray] = field(default_factory=dict)

    @classmethod
    def of(cls, model: fp.FixedPointNavHD, s_q15: np.ndarray) -> Frames:
        scores, actions = fp.infer(model, s_q15)
        return cls(model, fp.sin_features(model, s_q15), scores.astype(np.int64), actions)

    def at(self, m: int) -> np.ndarray:
        if m not in self.acc:
            self.acc[m] = fp.checkpoint_acc(self.model, self.h, m)
        return self.acc[m]

    def run(self, dims: tuple[int, ...], tables: list[np.ndarray]) -> dict:
        """The firmware's decisions with these checkpoint tables: agreement with the full
        argmax, dimensions summed and estimated instructions per frame."""
        action = self.full_action.copy()
        summed = np.full(len(action), self.model.n, dtype=np.int64)
        tested = np.zeros(len(action), dtype=np.int64)
        open_ = np.ones(len(action), dtype=bool)
        for m, table in zip(dims, tables, strict=True):
            tested += open_
            stop, lead = fp.checkpoint_decide(table, self.at(m), self.model.k)
            now = open_ & stop
            action[now], summed[now] = lead[now], m
            open_ &= ~stop
        instr = estimate(summed, tested, self.model.n)
        return {"agreement": float(np.mean(action == self.full_action)),
                "dims_mean": float(summed.mean()), "instructions_est_mean": float(instr.mean()),
                "stops": {str(m): float(np.mean(summed == m)) for m in (*dims, self.model.n)}}


def subsets(n: int, candidates: tuple[int, ...] = CANDIDATES,
            max_checkpoints: int = MAX_CHECKPOINTS) -> list[tuple[int, ...]]:
    """Checkpoint sets to try: up to max_checkpoints of the candidates below n, within the
    worst-case budget (the empty set, the full path, included)."""
    budget = int(((WORST_FACTOR - 1) * FULL_PATH - EE_FULL_EXTRA) // PER_CHECKPOINT)
    pts = [m for m in candidates if 0 < m < n and m % 4 == 0]
    return [s for r in range(min(max_checkpoints, budget, fp.EE_MAX) + 1)
            for s in itertools.combinations(pts, r)]


def stat_tables(calib: Frames, dims: tuple[int, ...], target: float = CALIBRATION_TARGET
                ) -> tuple[float, list[np.ndarray], dict]:
    """(z, tables, result on calib) for the statistical rule at these checkpoints: the
    smallest z of Z_GRID reaching `target` agreement on the calibration frames."""
    model = calib.model
    fits = [StatFit.fit(fp.partial_scores(model, calib.at(m), m), calib.full_scores)
            for m in dims]
    for z in Z_GRID:
        tables = [to_table(model, m, f.thresholds(z)) for m, f in zip(dims, fits, strict=True)]
        r = calib.run(dims, tables)
        if r["agreement"] >= target:
            return float(z), tables, r
    never = [to_table(model, m, np.full((model.k, model.k), np.inf)) for m in dims]
    return float("inf"), never, calib.run(dims, never)


def exact_tables(model: fp.FixedPointNavHD, dims: tuple[int, ...]) -> list[np.ndarray]:
    return [to_table(model, m, exact_thresholds(model, m)) for m in dims]


@dataclass
class Plan:
    """A fitted early exit: the quantized model carrying it and what it did on calibration."""

    model: fp.FixedPointNavHD
    rule: str
    dims: tuple[int, ...]
    z: float | None
    calibration: dict


def fit(quantize, calib_q15: np.ndarray, rule: str, checkpoints: tuple[int, ...] | None = None,
        target: float = CALIBRATION_TARGET, candidates: tuple[int, ...] = CANDIDATES,
        max_checkpoints: int = MAX_CHECKPOINTS) -> Plan:
    """The early exit of one rule. quantize(checkpoints) -> FixedPointNavHD (the exporter's
    `quantize_navhd` with its calibration frames and error feedback); checkpoints None: the
    cheapest set of `subsets` on the calibration frames, else exactly these. target: the
    statistical rule's agreement on the calibration frames."""
    if rule not in ("exact", "stat"):
        raise ValueError(f"early-exit rule must be 'exact' or 'stat', not {rule!r}")
    best: Plan | None = None
    first = quantize(())
    sets = [tuple(checkpoints)] if checkpoints is not None else subsets(
        first.n, candidates, max_checkpoints)
    for dims in sets:
        model = quantize(dims)
        calib = Frames.of(model, calib_q15)
        if rule == "exact":
            z, tables = None, exact_tables(model, dims)
            result = calib.run(dims, tables)
        else:
            z, tables, result = stat_tables(calib, dims, target)
        model.early_exit = fp.EarlyExit(RULES[rule], np.array(dims, dtype=np.int64),
                                        np.array(tables, dtype=np.int64).reshape(
                                            len(dims), model.k + model.k**2))
        plan = Plan(model, rule, dims, z, result)
        if best is None or result["instructions_est_mean"] < best.calibration[
                "instructions_est_mean"]:
            best = plan
    assert best is not None
    return best


def measure(model: fp.FixedPointNavHD, s_q15: np.ndarray) -> dict:
    """Held-out: the early-exit decisions (fp.infer_early) against the full fixed-point argmax."""
    frames = Frames.of(model, s_q15)
    ee = model.early_exit
    dims = tuple(int(m) for m in ee.dims) if ee is not None else ()
    tables = list(ee.table.astype(np.int64)) if ee is not None else []
    out = frames.run(dims, tables)
    _, actions, summed = fp.infer_early(model, s_q15, h=frames.h)
    assert np.array_equal(summed.mean(), out["dims_mean"]) or abs(
        summed.mean() - out["dims_mean"]) < 1e-9
    out["agreement_infer_early"] = float(np.mean(actions == frames.full_action))
    return out
