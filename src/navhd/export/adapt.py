"""On-board learning of C, the action hypervectors, in the firmware's integers (src/adapt.c).

B and b stay; the stored rows of C (and K, the folded sin(b) term) change in RAM. The score of
action a is sum_i w_i Cq[a, i] f_i with the feature f_i = SIN_Q14(phase_i) - SIN_Q14(b_i) (the
state hypervector h the inference computes, minus its constant part), so one update moves one
action's hypervector towards h and another's away from it, by the same amount in every
dimension's own float units:

    delta_i = clip(round(rate * f_i / 2^(16 + s_i)), -max_step, max_step)
        s_i = fine_shift for the coarse dimensions (their int8 step is 2^fine_shift coarser), 0
    Cq[up, i] += delta_i,  Cq[down, i] -= delta_i             (each saturated to -127..127)
    K[a] += sum_i w_i (new - old Cq[a, i]) SIN_Q14(b_i)         (exact: the scores stay exact)

The update is zero-sum over actions, which is what the centred, implied last row needs: raising
the implied action is lowering the stored one it is paired with. An update whose worst-case
score (any input, as `check_score_range`) would not fit int32 is refused and C stays as it was.

Two sources pick (up, down) for a recorded decision (its h, its action, its runner-up):
- imitation: a host label differing from the decision: up = label, down = the decision;
- reinforcement: the reward the next frame earns, r = +1 (REWARD_ALIVE) unless a valid range is
  under close_mm ("too close", the stand-in for a collision), then -100 (REWARD_CLOSE), as the
  simulator's alpha - 100 beta; a too-close frame lowers the action just taken and raises the
  runner-up (a perceptron step on a one-step reward).

A running average of r (Q8, r_avg += ((r << 8) - r_avg) >> AVG_SHIFT, from REWARD_ALIVE at the
start) under `rollback_below_q8`, once WARMUP frames were seen, rolls the model back to the C it
started from and switches learning off. `Learner` is the firmware's state machine, bit for bit.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

from navhd.export.fixed_point import (
    BLOB_HEADER,
    RANGE_INVALID,
    SIN_PEAK,
    FixedPointNavHD,
    from_blob,
    infer,
    sin_q14,
)

OFF, IMITATION, REINFORCE = 0, 1, 2  # mode bits (AdaptCommand)
RATE_SHIFT = 16
MAX_STEP = 8  # largest |delta| per dimension per update a command may ask for
REWARD_ALIVE = 1
REWARD_CLOSE = -100
AVG_SHIFT = 5  # running average over ~32 frames (~6 s at 5 Hz)
WARMUP = 32  # frames before the running average may roll back
DEFAULT_CLOSE_MM = 160  # just above the MB1010's 6-inch minimum range
DEFAULT_RATE = 16
DEFAULT_MAX_STEP = 2
DEFAULT_ROLLBACK_BELOW_Q8 = -20 * 256  # a too-close frame every ~5 frames, sustained


class AdaptRefused(ValueError):
    """An update the firmware refuses: same or unknown actions, or a score that could wrap."""


def state_hv(model: FixedPointNavHD, s_q15: np.ndarray) -> np.ndarray:
    """[N, n] int64: SIN_Q14(phase_i), the state hypervector the inference computes."""
    s = np.atleast_2d(np.asarray(s_q15, dtype=np.int64))
    acc = (s @ model.b_q.astype(np.int64).T) & 0xFFFFFFFF
    phase = ((acc << model.shift) + (model.b_phase.astype(np.int64) << 16)) & 0xFFFFFFFF
    return sin_q14(phase)


def sin_b(model: FixedPointNavHD) -> np.ndarray:
    """[n] int64: SIN_Q14(b_i), the constant part of every feature (folded into K)."""
    return sin_q14(model.b_phase.astype(np.int64) << 16)


def deltas(model: FixedPointNavHD, h: np.ndarray, rate: int, max_step: int) -> np.ndarray:
    """[n] int64: the per-dimension step of one update (before saturation of C)."""
    f = np.asarray(h, dtype=np.int64) - sin_b(model)
    shift = np.full(model.n, RATE_SHIFT, dtype=np.int64)
    shift[: model.fine_start] += model.fine_shift
    d = (f * int(rate) + (np.int64(1) << (shift - 1))) >> shift
    return np.clip(d, -int(max_step), int(max_step))


def worst_scores(model: FixedPointNavHD, c_q: np.ndarray, k_q: np.ndarray) -> np.ndarray:
    """[k] int64: the largest |score| any input can give, implied row included."""
    c = c_q.astype(np.int64) * model.c_weights()
    c = np.vstack([c, -c.sum(axis=0, keepdims=True)])
    k_full = np.concatenate([k_q.astype(np.int64), [-int(k_q.astype(np.int64).sum())]])
    return np.abs(c).sum(axis=1) * SIN_PEAK + np.abs(k_full)


def update(model: FixedPointNavHD, c_q: np.ndarray, k_q: np.ndarray, h: np.ndarray, up: int,
           down: int, rate: int, max_step: int) -> tuple[np.ndarray, np.ndarray]:
    """One zero-sum step (up towards h, down away from it): the new (c_q [k-1, n] int8,
    k_q [k-1] int32); rows k-1 (the implied one) are changed through the stored ones.

    Raises:
        AdaptRefused: up == down, an action out of range, a rate/step out of range, or a
            worst-case score that would not fit int32 (C unchanged).
    """
    k = model.k
    if up == down or not (0 <= up < k and 0 <= down < k):
        raise AdaptRefused(f"update up={up} down={down} of {k} actions")
    if not (0 <= rate <= 255 and 1 <= max_step <= MAX_STEP):
        raise AdaptRefused(f"rate {rate} / max_step {max_step} out of range")
    d = deltas(model, h, rate, max_step)
    c = c_q.astype(np.int64).copy()
    for row, sign in ((up, 1), (down, -1)):
        if row < k - 1:
            c[row] = np.clip(c[row] + sign * d, -127, 127)
    change = c - c_q.astype(np.int64)
    k_new = k_q.astype(np.int64) + change @ (model.c_weights() * sin_b(model))
    if np.any(np.abs(k_new) >= 2**31) or np.any(worst_scores(model, c, k_new) >= 2**31):
        raise AdaptRefused("the update would let a score overflow int32")
    return c.astype(np.int8), k_new.astype(np.int32)


def runner_up(scores: np.ndarray) -> int:
    """The highest-scoring action other than the argmax (the first of equal scores)."""
    s = np.asarray(scores, dtype=np.int64)
    best = int(np.argmax(s))
    rest = s.copy()
    rest[best] = np.iinfo(np.int64).min
    return int(np.argmax(rest))


def reward(min_mm: int, close_mm: int) -> int:
    """The on-board reward of a frame whose nearest valid reading is min_mm."""
    return REWARD_CLOSE if min_mm < close_mm else REWARD_ALIVE


def nearest_mm(mm: np.ndarray) -> int:
    """The nearest valid reading (NaN ones, RANGE_INVALID, carry no information)."""
    v = np.asarray(mm, dtype=np.int64)
    v = v[v < RANGE_INVALID]
    return int(v.min()) if v.size else RANGE_INVALID


@dataclass
class Decision:
    stamp: tuple[int, int]
    action: int
    runner_up: int
    h: np.ndarray


@dataclass
class Learner:
    """navhd_adapt_t: learning on the decisions the model makes, its C in "RAM" (c_q, k_q).

    `decide` infers on the adapted model and records the decision (h, action, runner-up);
    `observe` is called after it on the same frame: the reward that frame earns belongs to the
    previous decision. `label` is a host's corrective Action for one of the last two decisions
    (by stamp; (0, 0) = the latest).
    """

    model: FixedPointNavHD
    mode: int = IMITATION | REINFORCE
    rate: int = DEFAULT_RATE
    max_step: int = DEFAULT_MAX_STEP
    close_mm: int = DEFAULT_CLOSE_MM
    rollback_below_q8: int = DEFAULT_ROLLBACK_BELOW_Q8
    c_q: np.ndarray = field(init=False)
    k_q: np.ndarray = field(init=False)
    reward_avg_q8: int = field(init=False, default=REWARD_ALIVE << 8)
    frames: int = field(init=False, default=0)
    updates: int = field(init=False, default=0)
    refused: int = field(init=False, default=0)
    rolled_back: bool = field(init=False, default=False)
    decisions: list[Decision] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        if self.model.d != 8 or self.model.k != 4 or self.model.n > 512:
            raise ValueError("on-board learning takes the SMLAD path's models (d 8, k 4, n<=512)")
        if not (0 <= self.rate <= 255 and 1 <= self.max_step <= MAX_STEP):
            raise ValueError(f"rate {self.rate} / max_step {self.max_step} out of range")
        self.c_q = self.model.c_q.copy()
        self.k_q = self.model.k_q.copy()

    def adapted(self) -> FixedPointNavHD:
        m = self.model
        return FixedPointNavHD(m.version, m.shift, m.score_scale, m.max_range_mm, m.b_q,
                               m.b_phase, self.c_q, self.k_q, m.fine_start, m.fine_shift)

    def decide(self, stamp: tuple[int, int], s_q15: np.ndarray) -> tuple[int, np.ndarray]:
        model = self.adapted()
        scores, actions = infer(model, s_q15)
        action = int(actions[0])
        h = state_hv(model, s_q15)[0]
        self.decisions = (self.decisions + [Decision(stamp, action, runner_up(scores[0]), h)])[-2:]
        return action, scores[0]

    def _step(self, dec: Decision, up: int, down: int) -> bool:
        try:
            self.c_q, self.k_q = update(self.model, self.c_q, self.k_q, dec.h, up, down,
                                        self.rate, self.max_step)
        except AdaptRefused:
            self.refused += 1
            return False
        self.updates += 1
        return True

    def observe(self, min_mm: int) -> bool:
        """The frame just decided on, seen as the outcome of the decision before it. Returns
        True when the running average rolled the model back (learning is then off)."""
        if self.mode == OFF:
            return False
        r = reward(min_mm, self.close_mm)
        self.frames += 1
        self.reward_avg_q8 += ((r << 8) - self.reward_avg_q8) >> AVG_SHIFT
        if self.mode & REINFORCE and r == REWARD_CLOSE and len(self.decisions) == 2:
            prev = self.decisions[0]
            self._step(prev, prev.runner_up, prev.action)
        if self.frames >= WARMUP and self.reward_avg_q8 < self.rollback_below_q8:
            self.rollback()
            return True
        return False

    def label(self, stamp: tuple[int, int], action: int) -> bool:
        """A host's corrective label; True when it changed C."""
        if not self.mode & IMITATION or not self.decisions or not 0 <= action < self.model.k:
            return False
        dec = self.decisions[-1] if stamp == (0, 0) else next(
            (d for d in reversed(self.decisions) if d.stamp == stamp), None)
        if dec is None or dec.action == action:
            return False
        return self._step(dec, action, dec.action)

    def rollback(self) -> None:
        self.c_q, self.k_q = self.model.c_q.copy(), self.model.k_q.copy()
        self.mode = OFF
        self.rolled_back = True
        self.decisions = []


def c_offset(model: FixedPointNavHD) -> int:
    """Byte offset of the C section in the model's blob (model.h: after max_range, B, b)."""
    up = lambda x: (x + 3) & ~3  # noqa: E731
    return BLOB_HEADER + up(2 * model.d) + 2 * model.n * model.d + 2 * model.n


def adapted_blob(base_blob: bytes, c_q: np.ndarray, k_q: np.ndarray) -> bytes:
    """The base blob with its C and K replaced (and its CRC): what the firmware reads back."""
    model = from_blob(base_blob)
    n, k = model.n, model.k
    if c_q.shape != (k - 1, n) or k_q.shape != (k - 1,):
        raise ValueError(f"C {c_q.shape} / K {k_q.shape} do not fit the blob's model")
    off = c_offset(model)
    blocked = np.ascontiguousarray(c_q.astype(np.int8).reshape(k - 1, n // 4, 4)
                                   .transpose(1, 0, 2)).tobytes()
    body = (base_blob[:off] + blocked + k_q.astype("<i4").tobytes())
    if len(body) != len(base_blob) - 4:
        raise ValueError("blob layout mismatch")
    return body + struct.pack("<I", zlib.crc32(body))
