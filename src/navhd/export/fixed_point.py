"""The exact integer NavHD the firmware runs, and its blob format (firmware/include/navhd/model.h).

Float model: h = cos(B s + b) * sin(B s), scores = C h. With
cos(x + b) sin(x) = (sin(2x + b) - sin(b)) / 2 the firmware needs one table lookup per dimension:

    phase_i = ((sum_j Bq[i, j] s_q15[j]) << shift) + (b_phase[i] << 16)        (mod 2^32)
    score_a = (sum_{i < f} Cq[a, i] SIN_Q14(phase_i)) << fine_shift
              + sum_{i >= f} Cq[a, i] SIN_Q14(phase_i) - K[a]          for a < k - 1
    score_{k-1} = -(score_0 + ... + score_{k-2})

A turn (2 pi) is 2^32, Bq = round(B / pi * 2^(17 - shift)) in int16, b_phase = b / 2 pi * 2^16,
C is centred over actions (so its last row is minus the sum of the others and is not stored),
Cq = round(C / step_i) in int8 with error feedback, where the dimensions from f = fine_start on
(the ones whose C is small, moved last) have a step 2^fine_shift times finer, and K[a] folds the
sin(b) term the same way. SIN_Q14 is a linearly interpolated half-turn table (`sin_q14`).
float score = int score * score_scale, score_scale = fine step / 2^15 (the 1/2 of the identity
and the Q14 of the table). Everything here is integer numpy, so `infer` gives the firmware's
scores bit for bit.
"""
from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass

import numpy as np

from navhd import actions

SIN_LERP_BITS = 5  # 2^5 linear pieces per half-turn (firmware/src/infer_m4.S hard-codes it)
SIN_LERP_SIZE = 1 << SIN_LERP_BITS
SIN_AMPLITUDE = 16384  # Q14
BLOB_MAGIC = b"NHD1"
BLOB_FORMAT = 2  # 2: interpolated sine, two C steps, no implied last row of C; 1 is refused
BLOB_FORMAT_EARLY = 3  # format 2 + the early-exit section before the CRC (`EarlyExit`)
EE_MAX = 4  # checkpoints a format 3 blob may carry
# the section: u8 count, u8 rule, u16 dims[count], 0 to 4-align, i32 o[1..k-1] and T[k][k - 1]
# per checkpoint
RULE_NONE, RULE_EXACT, RULE_STAT = 0, 1, 2  # what the thresholds were fitted for (informative)
INT32_MAX = 2**31 - 1
FINE_SHIFT = 2  # the small-C dimensions get int8 steps 4x finer
BLOB_HEADER = 24
# magic, format, header size, model_version, n, d u8, k u8, fine_start, shift, fine_shift, scale
HEADER_LAYOUT = "<4sHHIHBBHBBf"
MAX_FINE_SHIFT = 8
MAX_D = 16
MAX_K = 8
RANGE_TOO_CLOSE = 0
RANGE_MAX_MM = 65533
RANGE_INVALID = 65534
RANGE_NO_ECHO = 65535
Q15_ONE = 32767


def _lerp_piece(j: int) -> tuple[int, int]:
    """(v, dv) of half-turn piece j: v + floor(f dv / 2^16) for the 16-bit fraction f fits
    16384 sin(phase) - 0.5 in least squares (the -0.5 makes the one's complement of a value its
    negative on the other half-turn; the offset is common to every lookup, so it cancels
    against K). The real line fit, then a small integer search on the exact integer formula
    around it."""
    f = np.arange(0, 65536, 64, dtype=np.int64)
    u = f / 65536.0
    target = SIN_AMPLITUDE * np.sin((j + u) * math.pi / SIN_LERP_SIZE) - 0.5
    slope = float(np.mean((u - u.mean()) * (target - target.mean())) / np.var(u))
    v0, dv0 = round(float(target.mean()) - slope * float(u.mean())), round(slope)
    best_err, best = math.inf, (v0, dv0)
    for v in range(v0 - 2, v0 + 3):
        for dv in range(dv0 - 3, dv0 + 4):
            err = float(np.sum((v + ((f * dv) >> 16) - target) ** 2))
            if err < best_err:
                best_err, best = err, (v, dv)
    return best


def sine_table() -> np.ndarray:
    """[SIN_LERP_SIZE, 2] int64: (v, dv) per piece of the first half-turn."""
    return np.array([_lerp_piece(j) for j in range(SIN_LERP_SIZE)], dtype=np.int64)


SIN_LERP = sine_table()
# |SIN_Q14| never exceeds this (each piece is monotonic, so its ends bound it; +1: the one's
# complement on the other half-turn).
SIN_PEAK = int(np.max(np.abs(np.concatenate(
    [SIN_LERP[:, 0], SIN_LERP[:, 0] + ((65535 * SIN_LERP[:, 1]) >> 16)])))) + 1


def sin_q14(phase: np.ndarray) -> np.ndarray:
    """16384 sin(2 pi phase / 2^32) - 0.5, within a few units, as navhd_sin_q14 computes it:
    bits 30..26 of the phase pick a piece of the half-turn table, bits 25..10 interpolate
    (SMLAWT), bit 31 takes the one's complement (the other half-turn). int64 array out."""
    p = np.asarray(phase, dtype=np.int64) & 0xFFFFFFFF
    idx = (p >> (31 - SIN_LERP_BITS)) & (SIN_LERP_SIZE - 1)
    frac = (p >> (15 - SIN_LERP_BITS)) & 0xFFFF
    h = SIN_LERP[idx, 0] + ((frac * SIN_LERP[idx, 1]) >> 16)
    return np.where(p >> 31 == 1, ~h, h)


@dataclass
class EarlyExit:
    """The early-exit section of a format 3 blob (firmware/include/navhd/model.h).

    At checkpoint c, after the first dims[c] dimensions (a multiple of 4, increasing, < n), the
    firmware has acc_a = sum_{i < m} w_i Cq[a, i] SIN_Q14(phase_i) for the stored rows (w_i = 1
    before fine_start; once m >= fine_start the coarse sums are shifted as in the full path) and
    acc_{k-1} = -(the others). With table[c] = (o[k], T[k][k]):

        u_a = acc_a - o_a,  L = argmax u (first on ties),
        stop iff u_L - u_b > T[L][b] for every b             (int32, wrapping)

    and then it answers L with the partial scores P_a = (acc_a << sc) - K_a (sc = fine_shift
    before fine_start, else 0; the last one minus the others), having summed dims[c]
    dimensions. Both rules are such tables (`navhd.export.early_exit` fits them): the exact
    rule's T bounds what the remaining dimensions can move, the statistical one's is fitted on
    calibration frames; their T[L][L] is INT32_MIN (the leader passes against itself) and their
    o_0 is 0 (only o's differences matter). The blob leaves both out (`to_blob`): o_1..o_{k-1},
    then row L of T as T[L][L + 1], ..., T[L][L + k - 1], indices mod k. No checkpoint: the full
    path.

    Shapes: dims [c] int, table [c, k + k * k] int32.
    """

    rule: int
    dims: np.ndarray
    table: np.ndarray

    @property
    def count(self) -> int:
        return int(len(self.dims))


@dataclass
class FixedPointNavHD:
    """A quantized NavHD model, the arrays exactly as the blob stores them.

    Shapes: max_range_mm [d] u16, b_q [n, d] i16, b_phase [n] u16, c_q [k - 1, n] i8,
    k_q [k - 1] i32. The last action's row is -(sum of the others): C is centred over actions,
    so it is implied and not stored (`full_c`). Dimensions from fine_start on (a multiple of 4)
    count 2^-fine_shift as much as the others (`c_weights`).
    """

    version: int
    shift: int
    score_scale: float
    max_range_mm: np.ndarray
    b_q: np.ndarray
    b_phase: np.ndarray
    c_q: np.ndarray
    k_q: np.ndarray
    fine_start: int = 0
    fine_shift: int = 0
    early_exit: EarlyExit | None = None  # None: format 2 (no section)

    @property
    def n(self) -> int:
        return int(self.b_q.shape[0])

    @property
    def d(self) -> int:
        return int(self.b_q.shape[1])

    @property
    def k(self) -> int:
        return int(self.c_q.shape[0]) + 1

    def c_weights(self) -> np.ndarray:
        """[n] int64: 2^fine_shift for the coarse dimensions, 1 for the fine ones."""
        return dim_weights(self.n, self.fine_start, self.fine_shift)

    def full_c(self) -> np.ndarray:
        """[k, n] int64: the stored rows and the implied last one, in fine steps."""
        c = self.c_q.astype(np.int64) * self.c_weights()
        return np.vstack([c, -c.sum(axis=0, keepdims=True)])


def dim_weights(n: int, fine_start: int, fine_shift: int) -> np.ndarray:
    w = np.ones(n, dtype=np.int64)
    w[:fine_start] = 1 << fine_shift
    return w


def fold_k(c_q: np.ndarray, b_phase: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """K[a] = sum_i w_i Cq[a, i] SIN_Q14(b_i): the constant sin(b) term per stored row."""
    h = sin_q14(b_phase.astype(np.int64) << 16) * weights
    return (c_q.astype(np.int64) @ h).astype(np.int32)


def _features(b_q: np.ndarray, b_phase: np.ndarray, shift: int, s_q15: np.ndarray) -> np.ndarray:
    """SIN(phase_i) - SIN(b_i) per dimension, the integers the scores are built from."""
    acc = (np.asarray(s_q15, dtype=np.int64) @ b_q.astype(np.int64).T) & 0xFFFFFFFF
    b32 = b_phase.astype(np.int64) << 16
    phase = ((acc << shift) + b32) & 0xFFFFFFFF
    return (sin_q14(phase) - sin_q14(b32)).astype(np.float64)


def _round_with_error_feedback(W: np.ndarray, H: np.ndarray, step: np.ndarray) -> np.ndarray:
    """Round W [k, n] to multiples of step [n] in [-127, 127], one dimension at a time, pushing
    each dimension's rounding error onto the dimensions not yet rounded in proportion to how the
    calibration features correlate (H = F^T F; the GPTQ / optimal-brain-quantizer update). This
    keeps the scores, not the weights, close to the float ones. The fine dimensions come last,
    so they absorb what the coarse ones leave."""
    W = W.copy()
    n = W.shape[1]
    damp = 0.01 * float(np.trace(H)) / n
    U = np.linalg.cholesky(np.linalg.inv(H + damp * np.eye(n))).T  # upper, H^-1 = U^T U
    Q = np.zeros_like(W)
    for i in range(n):
        Q[:, i] = np.clip(np.rint(W[:, i] / step[i]), -127, 127)
        err = (W[:, i] - Q[:, i] * step[i]) / U[i, i]
        W[:, i + 1 :] -= np.outer(err, U[i, i + 1 :])
    return Q


def quantize_navhd(
    B: np.ndarray, b: np.ndarray, C: np.ndarray, max_range_m: np.ndarray, version: int = 0,
    calibration_q15: np.ndarray | None = None, checkpoints: tuple[int, ...] | None = None,
    feedback: str = "global",
) -> FixedPointNavHD:
    """Quantize float NavHD parameters.

    C is centred first (C - its mean over actions): the mean adds the same amount to every
    action's score, so the argmax is unchanged, and the int8 steps go to the differences that
    decide it. The scores the firmware reports are therefore centred too (sum over actions 0),
    and the last row is minus the sum of the others: it is not stored, and its score is exactly
    minus the sum of the other scores. The half of the dimensions whose C is smallest is moved
    last (the model does not depend on the order of its dimensions) and gets an int8 step
    2^FINE_SHIFT times finer.

    Args:
        B: [n, d] scaling matrix; b: [n] offsets (radians); C: [k, n] action memory.
        max_range_m: [d] each sensor's max_range in metres (the normalization).
        version: model_version the blob carries.
        calibration_q15: [N, d] typical inputs (firmware Q15); when given, C is rounded with
            error feedback on their features instead of to nearest. Keep them apart from the
            observations the agreement is measured on.
        checkpoints: None (the full path's quantization, above). A tuple (early exit, maybe
            empty): the dimensions keep the model's own order, since early exit reads its
            prefixes (a shaped model puts its decisive dimensions first), and the fine part is
            the longest suffix that fits the fine step, from the last checkpoint on at the
            earliest (a faded tail is all fine, so finer than with half the dimensions).
        feedback: with checkpoints, "global" (error feedback over all dimensions, as above: the
            full sum stays close to the float one; the statistical rule is fitted to the
            prefixes this gives) or "stretch" (error feedback inside each stretch between
            checkpoints only: every prefix a checkpoint reads is rounded faithfully on its own
            and no error of the prefix is written into the faded tail, which the exact rule must
            bound; the full sum then agrees less often with the float model).
    """
    B = np.asarray(B, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    C = np.asarray(C, dtype=np.float64)
    n, d = B.shape
    k = C.shape[0]
    if C.shape != (k, n) or b.shape != (n,):
        raise ValueError(f"shapes B {B.shape}, b {b.shape}, C {C.shape} do not match")
    if n % 4 or d % 2 or d > MAX_D or not 2 <= k <= MAX_K:
        raise ValueError(f"firmware needs n % 4 == 0, even d <= {MAX_D}, 2 <= k <= {MAX_K}; "
                         f"got n={n}, d={d}, k={k}")
    for name, arr in (("B", B), ("b", b), ("C", C), ("max_range", max_range_m)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} has NaN or Inf entries")
    max_range_mm = np.rint(np.asarray(max_range_m, dtype=np.float64) * 1000)
    if max_range_mm.shape != (d,) or np.any(max_range_mm < 1) or np.any(
        max_range_mm > RANGE_MAX_MM
    ):
        raise ValueError(f"max_range must be [d] in (0, {RANGE_MAX_MM / 1000}] m")
    C = (C - C.mean(axis=0, keepdims=True))[: k - 1]  # the last row is implied
    c_peak = float(np.max(np.abs(C))) or 1.0
    c_step = c_peak / 127
    # fine dimensions: the smallest |C|, as many as fit the fine step with room for the error
    # feedback (at most half), a multiple of 4 (whole SMLAD blocks)
    dim_peak = np.max(np.abs(C), axis=0)
    by_peak = np.argsort(dim_peak, kind="stable")
    small = dim_peak <= 0.75 * c_peak / (1 << FINE_SHIFT)
    if checkpoints is None:
        fits = int(np.sum(small))
        fine = np.sort(by_peak[: min(fits, n // 2) // 4 * 4])
        order = np.concatenate([np.setdiff1d(np.arange(n), fine), fine])
        fine_start = n - len(fine)
    else:
        checkpoints = _check_checkpoints(checkpoints, n)
        order = np.arange(n)
        fine_start = n
        lowest = max(checkpoints, default=0)
        while fine_start - 4 >= lowest and np.all(small[fine_start - 4 : fine_start]):
            fine_start -= 4
    B, b, C = B[order], b[order], C[:, order]
    weights = dim_weights(n, fine_start, FINE_SHIFT)
    steps = c_step * weights / (1 << FINE_SHIFT)  # coarse: c_step, fine: c_step / 2^shift
    turns = B / math.pi  # phase of 2x in turns per unit input
    peak = float(np.max(np.abs(turns))) or 1.0
    frac_bits = min(17, math.floor(math.log2(32767 / peak)))
    if frac_bits < 1:  # shift <= 16: the SMLAD path shifts b_phase by 16 - shift
        raise ValueError(f"|B| up to {peak * math.pi:.1f} does not fit int16 phase steps")
    shift = 17 - frac_bits
    b_q = np.clip(np.rint(turns * 2.0**frac_bits), -32768, 32767).astype(np.int16)
    b_phase = (np.rint(np.mod(b, 2 * math.pi) / (2 * math.pi) * 65536).astype(np.int64)
               % 65536).astype(np.uint16)
    if calibration_q15 is None or len(calibration_q15) < n:
        c_q = np.clip(np.rint(C / steps), -127, 127).astype(np.int8)
    else:
        F = _features(b_q, b_phase, shift, calibration_q15)
        if checkpoints is None or feedback == "global":
            c_q = _round_with_error_feedback(C, F.T @ F, steps).astype(np.int8)
        else:  # one stretch at a time: no error crosses a checkpoint
            if feedback != "stretch":
                raise ValueError(f"feedback must be 'global' or 'stretch', not {feedback!r}")
            edges = [0, *checkpoints, n]
            c_q = np.zeros(C.shape, dtype=np.int8)
            for lo, hi in zip(edges[:-1], edges[1:], strict=True):
                Fs = F[:, lo:hi]
                c_q[:, lo:hi] = _round_with_error_feedback(C[:, lo:hi], Fs.T @ Fs, steps[lo:hi])
    model = FixedPointNavHD(
        version=int(version),
        shift=shift,
        score_scale=float(np.float32(c_step / (1 << FINE_SHIFT) / 32768)),
        max_range_mm=max_range_mm.astype(np.uint16),
        b_q=b_q,
        b_phase=b_phase,
        c_q=c_q,
        k_q=fold_k(c_q, b_phase, weights),
        fine_start=fine_start,
        fine_shift=FINE_SHIFT,
    )
    check_score_range(model)
    return model


def _check_checkpoints(checkpoints: tuple[int, ...], n: int,
                       fine_start: int | None = None) -> tuple[int, ...]:
    """Checkpoints as the firmware takes them: at most EE_MAX increasing multiples of 4 in
    (0, n), in the coarse part or at its end (<= fine_start, when known)."""
    dims = tuple(int(m) for m in checkpoints)
    top = n - 1 if fine_start is None else min(n - 1, fine_start)
    if len(dims) > EE_MAX or any(m % 4 or not 0 < m <= top for m in dims) or list(
            dims) != sorted(set(dims)):
        raise ValueError(f"early-exit checkpoints must be at most {EE_MAX} increasing multiples "
                         f"of 4 in (0, {top}]; got {dims}")
    return dims


def check_score_range(model: FixedPointNavHD) -> None:
    """Raise ValueError unless every score, the implied last one included, fits int32 for any
    input (|SIN_Q14| <= SIN_PEAK), so the firmware's 32-bit accumulators cannot wrap."""
    c = model.full_c()
    k_full = np.concatenate([model.k_q.astype(np.int64), [-int(model.k_q.astype(np.int64).sum())]])
    worst = np.abs(c).sum(axis=1) * SIN_PEAK + np.abs(k_full)
    if np.any(worst >= 2**31):
        raise ValueError("C is too large for the firmware's int32 scores "
                         f"(worst case {int(worst.max())})")


def ranges_to_mm(ranges_m: np.ndarray) -> np.ndarray:
    """navhd_range_m_to_mm: float32 metres to u16 mm with REP 117 sentinels (float32 math)."""
    r = np.asarray(ranges_m, dtype=np.float32)
    out = np.empty(r.shape, dtype=np.uint16)
    with np.errstate(invalid="ignore", over="ignore"):
        mm = (r * np.float32(1000.0) + np.float32(0.5)).astype(np.float32)
        finite_mm = np.minimum(np.where(np.isfinite(mm), mm, 0), RANGE_MAX_MM).astype(np.uint32)
    out[...] = finite_mm.astype(np.uint16)
    out[r >= np.float32(65.5)] = RANGE_MAX_MM
    out[r > np.float32(3.0e38)] = RANGE_NO_ECHO
    out[r <= 0] = RANGE_TOO_CLOSE
    out[np.isnan(r)] = RANGE_INVALID
    return out


def normalize_q15(mm: np.ndarray, max_range_mm: np.ndarray) -> np.ndarray:
    """navhd_normalize_q15: clip(range / max_range, 0, 1) as Q15 (1.0 -> 32767)."""
    mm = np.asarray(mm, dtype=np.int64)
    mx = np.asarray(max_range_mm, dtype=np.int64)
    q = (mm << 15) // mx
    q = np.where((mm >= RANGE_INVALID) | (mm >= mx), Q15_ONE, q)
    return q.astype(np.int16)


def observe_q15(ranges_m: np.ndarray, model: FixedPointNavHD) -> np.ndarray:
    """What the firmware feeds the model for a RangeArray: NaN (unknown) reads as 0, too close."""
    mm = ranges_to_mm(ranges_m)
    mm = np.where(mm == RANGE_INVALID, RANGE_TOO_CLOSE, mm)
    return normalize_q15(mm, model.max_range_mm)


def infer(model: FixedPointNavHD, s_q15: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Integer scores and actions, bit for bit navhd_infer.

    Shapes:
        s_q15 [N, d] (or [d]) int16 in 0..32767 -> scores [N, k] int32, actions [N] int64.
    """
    s = np.atleast_2d(np.asarray(s_q15, dtype=np.int64))
    if s.shape[1] != model.d or np.any(s < 0) or np.any(s > Q15_ONE):
        raise ValueError(f"s_q15 must be [N, {model.d}] in 0..32767")
    acc = (s @ model.b_q.astype(np.int64).T) & 0xFFFFFFFF  # [N, n], wraps like uint32
    phase = ((acc << model.shift) + (model.b_phase.astype(np.int64) << 16)) & 0xFFFFFFFF
    h = sin_q14(phase) * model.c_weights()
    scores = h @ model.c_q.astype(np.int64).T - model.k_q.astype(np.int64)
    scores = np.hstack([scores, -scores.sum(axis=1, keepdims=True)])
    if np.any(np.abs(scores) >= 2**31):
        raise OverflowError("score outside int32: the model's C is too large for the firmware")
    scores = scores.astype(np.int32)
    return scores, np.argmax(scores, axis=1)  # argmax picks the first of equal scores, as C does


def _wrap32(x: np.ndarray) -> np.ndarray:
    """int64 values mod 2^32 as int32 (two's complement), kept in int64."""
    x = np.asarray(x, dtype=np.int64) & 0xFFFFFFFF
    return np.where(x >= 2**31, x - 2**32, x)


def sin_features(model: FixedPointNavHD, s_q15: np.ndarray) -> np.ndarray:
    """[N, n] int64: SIN_Q14(phase_i), what the encoder writes into h."""
    s = np.atleast_2d(np.asarray(s_q15, dtype=np.int64))
    acc = (s @ model.b_q.astype(np.int64).T) & 0xFFFFFFFF
    return sin_q14(((acc << model.shift) + (model.b_phase.astype(np.int64) << 16)) & 0xFFFFFFFF)


def checkpoint_shift(model: FixedPointNavHD, m: int) -> int:
    """sc: the accumulators after m dimensions are in units of 2^sc fine steps (before
    fine_start the coarse sums are not shifted yet)."""
    return model.fine_shift if m < model.fine_start else 0


def checkpoint_acc(model: FixedPointNavHD, h: np.ndarray, m: int) -> np.ndarray:
    """[N, k] int64 (int32 values): the firmware's accumulators after the first m dimensions,
    the implied last row included, wrapping as uint32 sums do."""
    w = np.ones(m, dtype=np.int64)
    if m >= model.fine_start:
        w[: model.fine_start] = 1 << model.fine_shift
    acc = _wrap32(h[:, :m] @ (model.c_q[:, :m].astype(np.int64) * w).T)
    return np.hstack([acc, _wrap32(-acc.sum(axis=1, keepdims=True))])


def partial_scores(model: FixedPointNavHD, acc: np.ndarray, m: int) -> np.ndarray:
    """[N, k]: the scores answered on a stop after m dimensions, (acc_a << sc) - K_a and the
    implied last one (the later dimensions' variable part left out)."""
    rows = _wrap32((acc[:, :-1] << checkpoint_shift(model, m)) - model.k_q.astype(np.int64))
    return np.hstack([rows, _wrap32(-rows.sum(axis=1, keepdims=True))])


def checkpoint_decide(table: np.ndarray, acc: np.ndarray, k: int) -> tuple[np.ndarray,
                                                                           np.ndarray]:
    """(stop [N] bool, leader [N]) of one checkpoint's table (EarlyExit) on accumulators [N, k],
    exactly as the firmware tests it."""
    o = table[:k].astype(np.int64)
    t = table[k:].astype(np.int64).reshape(k, k)
    u = _wrap32(acc - o)
    lead = np.argmax(u, axis=1)  # first of equal values, as the C loop
    rows = np.arange(len(u))
    diff = _wrap32(u[rows, lead][:, None] - u)
    return np.all(diff > t[lead], axis=1), lead  # b = L too: T[L][L] is INT32_MIN


def infer_early(model: FixedPointNavHD, s_q15: np.ndarray,
                h: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(scores [N, k] int32, actions [N], dimensions summed [N]), bit for bit navhd_infer with
    the model's early-exit section (`EarlyExit`; none or no checkpoint: `infer`, n summed).
    A frame that stops answers its partial scores. `h`: sin_features(model, s_q15) if known."""
    scores, actions = infer(model, s_q15)
    scores, actions = scores.astype(np.int64), actions.astype(np.int64)
    dims = np.full(len(actions), model.n, dtype=np.int64)
    ee = model.early_exit
    if ee is None or ee.count == 0:
        return scores.astype(np.int32), actions, dims
    h = sin_features(model, s_q15) if h is None else h
    open_ = np.ones(len(actions), dtype=bool)
    for m, table in zip(ee.dims, ee.table, strict=True):
        m = int(m)
        acc = checkpoint_acc(model, h, m)
        stop, lead = checkpoint_decide(table, acc, model.k)
        now = open_ & stop
        scores[now] = partial_scores(model, acc[now], m)
        actions[now], dims[now] = lead[now], m
        open_ &= ~stop
    return scores.astype(np.int32), actions, dims


def float_scores(model: FixedPointNavHD, scores: np.ndarray) -> np.ndarray:
    """The firmware's float scores: (float)score * score_scale, in float32."""
    return np.asarray(scores, dtype=np.float32) * np.float32(model.score_scale)


# --- blob --------------------------------------------------------------------------------------


def _pad4(data: bytes) -> bytes:
    return data + b"\0" * (-len(data) % 4)


def _ee_head(count: int) -> int:
    """Bytes of a format 3 section before its tables: count, rule, dims[count], padding."""
    return (2 + 2 * count + 3) & ~3


def blob_size(n: int, d: int, k: int, checkpoints: int | None = None) -> int:
    """Bytes of a blob (CRC included): format 2, or format 3 with that many checkpoints."""
    up = lambda x: (x + 3) & ~3  # noqa: E731
    ee = 0 if checkpoints is None else _ee_head(checkpoints) + 4 * checkpoints * (k * k - 1)
    return (BLOB_HEADER + up(2 * d) + up(2 * n * d) + up(2 * n) + up(n * (k - 1)) + 4 * (k - 1)
            + ee + 4)


def _rotation(k: int) -> np.ndarray:
    """[k, k - 1] indices into T's row-major [k, k]: row L's (L + j) mod k for j = 1..k - 1,
    the off-diagonal thresholds in the order the blob stores them."""
    lead = np.arange(k)[:, None]
    return lead * k + (lead + np.arange(1, k)[None, :]) % k


def _early_exit_bytes(ee: EarlyExit, n: int, k: int, model: FixedPointNavHD) -> bytes:
    dims = _check_checkpoints(tuple(int(m) for m in ee.dims), n, model.fine_start)
    table = np.asarray(ee.table, dtype=np.int64)
    if table.shape != (len(dims), k + k * k) or np.any(np.abs(table + 0.5) > 2**31):
        raise ValueError(f"early-exit table must be [{len(dims)}, {k + k * k}] int32")
    t = table[:, k:]
    if np.any(t[:, np.arange(k) * (k + 1)] != -(2**31)) or np.any(table[:, 0] != 0):
        raise ValueError("early-exit table: o_0 must be 0 and T[L][L] INT32_MIN (the blob "
                         "leaves them out; early_exit.to_table writes them so)")
    head = struct.pack(f"<BB{len(dims)}H", len(dims), int(ee.rule), *dims)
    rows = np.concatenate([table[:, 1:k], t[:, _rotation(k).reshape(-1)]], axis=1)
    return head.ljust(_ee_head(len(dims)), b"\0") + rows.astype("<i4").tobytes()


def to_blob(model: FixedPointNavHD) -> bytes:
    """The blob `navhd export` writes and ModelChunk carries (layout in model.h)."""
    n, d, k = model.n, model.d, model.k
    ee = model.early_exit
    header = struct.pack(
        HEADER_LAYOUT, BLOB_MAGIC, BLOB_FORMAT if ee is None else BLOB_FORMAT_EARLY,
        BLOB_HEADER, model.version, n, d, k, model.fine_start, model.shift, model.fine_shift,
        model.score_scale,
    )
    # C in blocks of 4 dimensions per stored action: [n/4][k - 1][4].
    c_blocked = model.c_q.reshape(k - 1, n // 4, 4).transpose(1, 0, 2)
    body = b"".join([
        header,
        _pad4(model.max_range_mm.astype("<u2").tobytes()),
        _pad4(model.b_q.astype("<i2").tobytes()),
        _pad4(model.b_phase.astype("<u2").tobytes()),
        _pad4(np.ascontiguousarray(c_blocked).astype(np.int8).tobytes()),
        model.k_q.astype("<i4").tobytes(),
        b"" if ee is None else _early_exit_bytes(ee, n, k, model),
    ])
    return body + struct.pack("<I", zlib.crc32(body))


def from_blob(blob: bytes) -> FixedPointNavHD:
    """Parse and check a blob like navhd_model_parse; raises ValueError naming the fault."""
    if len(blob) < BLOB_HEADER + 4:
        raise ValueError(f"blob of {len(blob)} bytes is shorter than its header")
    magic, fmt, hsize = struct.unpack_from("<4sHH", blob)
    if magic != BLOB_MAGIC:
        raise ValueError("not a NavHD fixed-point blob (magic)")
    if fmt not in (BLOB_FORMAT, BLOB_FORMAT_EARLY):
        raise ValueError(f"blob format {fmt} is not supported (this firmware reads formats "
                         f"{BLOB_FORMAT} and {BLOB_FORMAT_EARLY}); export the model again with "
                         "`navhd export`")
    if hsize != BLOB_HEADER:
        raise ValueError(f"blob header of {hsize} bytes, format {fmt} has {BLOB_HEADER}")
    _, _, _, version, n, d, k, fine_start, shift, fine_shift, scale = struct.unpack_from(
        HEADER_LAYOUT, blob
    )
    if not n or n % 4 or not d or d % 2 or d > MAX_D or k < 2 or k > MAX_K or shift > 16:
        raise ValueError(f"bad shape n={n} d={d} k={k} shift={shift}")
    if fine_start > n or fine_start % 4 or fine_shift > MAX_FINE_SHIFT:
        raise ValueError(f"bad fine part: from {fine_start} of {n}, shift {fine_shift}")
    count = None
    if fmt == BLOB_FORMAT_EARLY:
        at = blob_size(n, d, k) - 4
        if len(blob) < at + 4:
            raise ValueError("format 3 blob without its early-exit section")
        count, rule = blob[at], blob[at + 1]
        if count > EE_MAX:
            raise ValueError(f"bad early-exit section: {count} checkpoints")
        # the first format 3 layout (u16 0, u16 dims[4], o[k] and all of T[k][k]; never
        # shipped): its length (navhd_model_parse refuses it by its length too)
        if len(blob) == blob_size(n, d, k) + 12 + 4 * count * (k + k * k):
            raise ValueError("format 3 blob in the first early-exit layout (12 + 4 (k + k k) "
                             "bytes a checkpoint): export the model again with `navhd export`")
    if len(blob) != blob_size(n, d, k, count):
        raise ValueError(f"blob is {len(blob)} bytes, shape says {blob_size(n, d, k, count)}")
    if count is not None:
        slots = struct.unpack_from(f"<{count}H", blob, at + 2)
        _check_checkpoints(tuple(slots), n, fine_start)
    (crc,) = struct.unpack_from("<I", blob, len(blob) - 4)
    if zlib.crc32(blob[:-4]) != crc:
        raise ValueError("blob CRC-32 mismatch")
    off = BLOB_HEADER

    def take(dtype: str, count: int) -> np.ndarray:
        nonlocal off
        arr = np.frombuffer(blob, dtype=dtype, count=count, offset=off)
        off += (arr.nbytes + 3) & ~3
        return arr

    max_range_mm = take("<u2", d).astype(np.uint16)
    b_q = take("<i2", n * d).reshape(n, d).astype(np.int16)
    b_phase = take("<u2", n).astype(np.uint16)
    c_q = take("i1", n * (k - 1)).reshape(n // 4, k - 1, 4).transpose(1, 0, 2).reshape(k - 1, n)
    k_q = take("<i4", k - 1).astype(np.int32)
    ee = None
    if count is not None:
        off += _ee_head(count)
        rows = take("<i4", count * (k * k - 1)).reshape(count, k * k - 1).astype(np.int64)
        t = np.full((count, k * k), -(2**31), dtype=np.int64)
        t[:, _rotation(k).reshape(-1)] = rows[:, k - 1:]
        table = np.concatenate([np.zeros((count, 1), np.int64), rows[:, : k - 1], t],
                               axis=1).astype(np.int32)
        ee = EarlyExit(int(rule), np.array(slots, dtype=np.int64), table)
    return FixedPointNavHD(int(version), int(shift), float(scale), max_range_mm, b_q, b_phase,
                           c_q.astype(np.int8), k_q, int(fine_start), int(fine_shift), ee)


def c_sine_table_source() -> str:
    """firmware/src/sin_table.c, generated from SIN_LERP so C and Python share one table."""
    words = [(int(v) & 0xFFFF) | ((int(dv) & 0xFFFF) << 16) for v, dv in SIN_LERP]
    rows = ["    " + ", ".join(f"0x{w:08X}u" for w in words[i : i + 6]) + ","
            for i in range(0, len(words), 6)]
    return (
        "/* Generated by navhd.export.tables from navhd.export.fixed_point. Do not edit. */\n"
        '#include "navhd/model.h"\n\n'
        "/* Piece j of the first half-turn of 16384 sin - 0.5: value v (low halfword) and slope\n"
        " * dv (high halfword, for SMLAWT), fitted in least squares; see navhd_sin_q14. */\n"
        "const uint32_t navhd_sin_lerp_q14[NAVHD_SIN_LERP_SIZE] = {\n" + "\n".join(rows)
        + "\n};\n"
    )


# --- the firmware's decision on one RangeArray (firmware/src/app.c navhd_app_decide) -------------

ACTION_STOP = actions.STOP
REASON_GREEDY, REASON_MALFORMED, REASON_UNKNOWN = (
    actions.REASON_GREEDY, actions.REASON_MALFORMED, actions.REASON_UNKNOWN)
MAX_UNKNOWN = 2


def decide(model: FixedPointNavHD, ranges_m: list[float]) -> tuple[int, int, np.ndarray]:
    """(action, reason, float32 scores [4], NaN when none) the firmware answers a RangeArray
    with: a wrong count is MALFORMED, more than MAX_UNKNOWN NaN ranges UNKNOWN (both STOP),
    otherwise NaN reads as 0 (too close) and the model chooses."""
    none = np.full(4, np.nan, dtype=np.float32)
    r = np.asarray(ranges_m, dtype=np.float32)
    if r.shape != (model.d,):
        return ACTION_STOP, REASON_MALFORMED, none
    if int(np.isnan(r).sum()) > MAX_UNKNOWN:
        return ACTION_STOP, REASON_UNKNOWN, none
    scores, actions, _ = infer_early(model, observe_q15(r, model))
    out = none.copy()
    out[: model.k] = float_scores(model, scores[0])[:4]
    return int(actions[0]), REASON_GREEDY, out
