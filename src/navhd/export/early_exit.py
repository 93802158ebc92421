"""Early termination of fixed-point NavHD inference: stop summing dimensions once the leading
action is settled (firmware/include/navhd/model.h, blob format 3).

The dimensions are summed in their blob order, and at a few checkpoints m_j (export-time, each a
multiple of 4 and no later than fine_start, so the sums there are the coarse part's) the firmware
forms the scores of what it has seen, s_a = (acc_a << fine_shift) - Kx_a (the last action's is
minus the others', C being centred), and stops when the leader's margin over the runner-up
exceeds the checkpoint's threshold T_j. Two rules, one per blob (either can be run on any ET
blob):

- EXACT: Kx = the full K and T_j = SIN_PEAK * max over action pairs of
  sum_{i >= m_j} w_i |C_a,i - C_b,i|, the most the remaining dimensions can move any pair's
  difference (|SIN_Q14| <= SIN_PEAK whatever the input). A margin above it cannot be overturned:
  the action is the full sum's, always.
- STATISTICAL: Kx = the prefix's own sin(b) term (so s is the prefix's Q), whose trend
  a model trained with nested prefixes (`DQNConfig.prefix_weight`) carries on: the final margin
  is estimated as n / m_j times the prefix's. The spread of that estimate's error, sigma_j, is
  measured on calibration frames at export time; stop when the estimated margin exceeds
  z sigma_j, i.e. T_j = z sigma_j m_j / n (z = 3: a one-sided normal confidence of 99.87% per
  checkpoint).

On an early stop the scores reported are the prefix's s (not the full sum's).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from navhd.export import fixed_point as fp

RULE_NONE, RULE_EXACT, RULE_STAT = 0, 1, 2
RULES = {"none": RULE_NONE, "exact": RULE_EXACT, "stat": RULE_STAT}
MAX_CHECKPOINTS = 4
THRESHOLD_NEVER = 2**31 - 1  # a margin (int32) never exceeds it: no stop at that checkpoint


@dataclass
class EarlyExit:
    """The blob's early-termination section.

    Shapes: dims [c] (the checkpoints m_j = step, 2 step, ...), exact [c], stat [c] int32
    thresholds in fine score units, prefix_k [c, k - 1] int32 (the sin(b) term of the first
    m_j dimensions).
    """

    rule: int
    dims: np.ndarray
    exact: np.ndarray
    stat: np.ndarray
    prefix_k: np.ndarray

    def with_rule(self, rule: int) -> EarlyExit:
        return replace(self, rule=rule)


def _coarse_sums(model: fp.FixedPointNavHD, s_q15: np.ndarray, m: int) -> np.ndarray:
    """[N, k - 1] int64: sum_{i < m} Cq[a, i] SIN_Q14(phase_i), the firmware's accumulators."""
    s = np.atleast_2d(np.asarray(s_q15, dtype=np.int64))
    acc = (s @ model.b_q[:m].astype(np.int64).T) & 0xFFFFFFFF
    phase = ((acc << model.shift) + (model.b_phase[:m].astype(np.int64) << 16)) & 0xFFFFFFFF
    return fp.sin_q14(phase) @ model.c_q[:, :m].astype(np.int64).T


def _scores(acc: np.ndarray, fine_shift: int, kx: np.ndarray) -> np.ndarray:
    """[N, k]: s_a = acc_a 2^fine_shift - Kx_a and the implied last one."""
    s = acc * (1 << fine_shift) - kx.astype(np.int64)
    return np.hstack([s, -s.sum(axis=1, keepdims=True)])


def _lead_margin(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(argmax, first on ties; its margin over the best other score)."""
    lead = np.argmax(s, axis=1)
    top = s[np.arange(len(s)), lead]
    others = s.copy()
    others[np.arange(len(s)), lead] = np.iinfo(np.int64).min
    return lead, top - others.max(axis=1)


def exact_thresholds(model: fp.FixedPointNavHD, dims: np.ndarray) -> np.ndarray:
    c = model.full_c()  # [k, n] fine units
    k = model.k
    out = []
    for m in dims:
        tail = c[:, int(m):]
        worst = max(int(np.abs(tail[a] - tail[b]).sum())
                    for a in range(k) for b in range(a + 1, k))
        out.append(min(worst * fp.SIN_PEAK, THRESHOLD_NEVER))
    return np.array(out, dtype=np.int64)


def prefix_k(model: fp.FixedPointNavHD, dims: np.ndarray) -> np.ndarray:
    w = model.c_weights()
    h = fp.sin_q14(model.b_phase.astype(np.int64) << 16) * w
    return np.array([model.c_q[:, :int(m)].astype(np.int64) @ h[:int(m)] for m in dims],
                    dtype=np.int64)


def stat_thresholds(model: fp.FixedPointNavHD, dims: np.ndarray, kp: np.ndarray,
                    calibration_q15: np.ndarray, z: float) -> np.ndarray:
    """T_j = z sigma_j m_j / n, sigma_j the rms error of n / m_j times the prefix's pairwise
    score differences as an estimate of the full ones, over calibration frames and pairs."""
    full, _ = fp.infer(model, calibration_q15)
    full = full.astype(np.int64)
    k, n = model.k, model.n
    out = []
    for m, kx in zip(dims, kp, strict=True):
        s = _scores(_coarse_sums(model, calibration_q15, int(m)), model.fine_shift, kx)
        errs = [(full[:, a] - full[:, b]) - (s[:, a] - s[:, b]) * (n / m)
                for a in range(k) for b in range(a + 1, k)]
        sigma = float(np.sqrt(np.mean(np.square(errs))))
        out.append(min(math.ceil(z * sigma * m / n), THRESHOLD_NEVER))
    return np.array(out, dtype=np.int64)


def attach(model: fp.FixedPointNavHD, dims: tuple[int, ...], calibration_q15: np.ndarray,
           rule: str = "stat", z: float = 3.0) -> fp.FixedPointNavHD:
    """The model with an early-termination section (blob format 3) for these checkpoints."""
    d = np.array(sorted(dims), dtype=np.int64)
    if not 1 <= len(d) <= MAX_CHECKPOINTS or len(set(d.tolist())) != len(d):
        raise ValueError(f"1..{MAX_CHECKPOINTS} distinct checkpoints, got {dims}")
    if (d[0] % 4 or d[0] < 4 or np.any(d != d[0] * np.arange(1, len(d) + 1))
            or d[-1] > model.fine_start or d[-1] >= model.n):
        raise ValueError(f"checkpoints must be step, 2 step, ... (step a multiple of 4) up to "
                         f"fine_start ({model.fine_start}), got {dims}")
    if rule not in RULES:
        raise ValueError(f"rule must be one of {sorted(RULES)}, got {rule!r}")
    if not 0 < z < 600:
        raise ValueError(f"z must be in (0, 600), got {z}")
    # |s| must fit int32 and margins too: every partial score is within the full worst case
    c = model.full_c()
    worst = int((np.abs(c).sum(axis=1) * fp.SIN_PEAK).max()) + int(np.abs(model.k_q).sum()) * 2
    if 2 * worst >= 2**31:
        raise ValueError("scores too large for int32 margins; no early termination")
    kp = prefix_k(model, d)
    early = EarlyExit(
        rule=RULES[rule], dims=d, exact=exact_thresholds(model, d),
        stat=stat_thresholds(model, d, kp, calibration_q15, z), prefix_k=kp)
    return replace(model, early=early)


def infer_early(model: fp.FixedPointNavHD, s_q15: np.ndarray,
                rule: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scores [N, k] int32, actions [N] and the dimensions summed [N], bit for bit navhd_infer
    on a format 3 blob (rule: the blob's unless given; RULE_NONE sums everything)."""
    full, actions = fp.infer(model, s_q15)
    s_in = np.atleast_2d(np.asarray(s_q15))
    scores = full.astype(np.int64)
    done = np.full(len(s_in), model.n, dtype=np.int64)
    et = model.early
    rule = (et.rule if et is not None else RULE_NONE) if rule is None else rule
    if et is None or rule == RULE_NONE:
        return full, actions, done
    open_ = np.ones(len(s_in), dtype=bool)
    for j, m in enumerate(et.dims):
        kx = model.k_q if rule == RULE_EXACT else et.prefix_k[j]
        thr = et.exact[j] if rule == RULE_EXACT else et.stat[j]
        s = _scores(_coarse_sums(model, s_in, int(m)), model.fine_shift, np.asarray(kx))
        lead, margin = _lead_margin(s)
        stop = open_ & (margin > thr)
        scores[stop], actions[stop], done[stop] = s[stop], lead[stop], int(m)
        open_ &= ~stop
    return scores.astype(np.int32), actions, done


def measure(model: fp.FixedPointNavHD, s_q15: np.ndarray, z: float) -> dict:
    """Each rule's agreement with the full fixed-point argmax, mean and worst dimensions summed
    and how often it stops at each checkpoint, over frames [N, d]."""
    _, full = fp.infer(model, s_q15)
    out: dict = {"frames": len(s_q15)}
    assert model.early is not None
    for name, rule in (("exact", RULE_EXACT), ("stat", RULE_STAT)):
        _, actions, done = infer_early(model, s_q15, rule)
        points = [int(m) for m in model.early.dims] + [model.n]
        out[name] = {
            "agreement": float(np.mean(actions == full)),
            "dims_mean": float(done.mean()), "dims_max": int(done.max()),
            "stops": {str(m): int(np.sum(done == m)) for m in points},
        }
    out["z"] = z
    out["checkpoints"] = [int(m) for m in model.early.dims]
    return out
