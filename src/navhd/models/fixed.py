"""The firmware's integer NavHD as a registry model: a fixed-point blob in a host checkpoint.

The model the firmware runs after on-board learning exists only as a blob (its C changed on the
robot); `navhd adapt read` saves it as a checkpoint of this model, which `navhd eval`,
`policy_node` and `Policy` load like any other. Its buffers are the blob's arrays
(`navhd.export.fixed_point.FixedPointNavHD`) and `forward` is that module's `infer`, so its
decisions are the firmware's bit for bit on the same readings: an observation in [0, 1] (the
range over the sensor's max_range) is turned back into the firmware's millimetres
(round(obs * max_range_mm)) and its Q15 input, exactly for ranges given to the millimetre.
Not trainable (no gradient, no Q-learning rule): it is a record of what the robot runs.

Shapes:
    forward: s [N, d] in [0, 1] -> scores [N, k] float64 (the integer scores times score_scale:
    float64 keeps every int32 score exact, so the argmax is the firmware's).
"""
from __future__ import annotations

import numpy as np
import torch

from navhd.export.fixed_point import (
    RANGE_MAX_MM,
    FixedPointNavHD,
    infer,
    normalize_q15,
)
from navhd.models.base import Model


class NavHDFixed(Model):
    """Fixed-point NavHD (the blob's integers); see the module docstring.

    Args:
        n, d, k: hypervector length, sensors, actions (n % 4 == 0, even d <= 16).
        shift: the phase shift of B (fixed_point's `shift`, 0..16).
        fine_start, fine_shift: the dimensions from fine_start on count 2^-fine_shift as much.
    """

    gradient_free = True
    supports_rl = False
    trainable = False
    b_q: torch.Tensor
    b_phase: torch.Tensor
    c_q: torch.Tensor
    k_q: torch.Tensor
    max_range_mm: torch.Tensor
    score_scale: torch.Tensor

    def __init__(self, n: int = 256, d: int = 8, k: int = 4, shift: int = 0,
                 fine_start: int = 0, fine_shift: int = 0) -> None:
        super().__init__()
        self.hyper = {"n": n, "d": d, "k": k, "shift": shift, "fine_start": fine_start,
                      "fine_shift": fine_shift}
        self.n, self.d, self.k = n, d, k
        self.shift, self.fine_start, self.fine_shift = shift, fine_start, fine_shift
        self.register_buffer("b_q", torch.zeros(n, d, dtype=torch.int16))
        self.register_buffer("b_phase", torch.zeros(n, dtype=torch.int32))
        self.register_buffer("c_q", torch.zeros(k - 1, n, dtype=torch.int8))
        self.register_buffer("k_q", torch.zeros(k - 1, dtype=torch.int32))
        self.register_buffer("max_range_mm", torch.ones(d, dtype=torch.int32))
        self.register_buffer("score_scale", torch.ones((), dtype=torch.float32))

    @classmethod
    def from_fixed(cls, m: FixedPointNavHD) -> NavHDFixed:
        model = cls(m.n, m.d, m.k, m.shift, m.fine_start, m.fine_shift)
        model.b_q.copy_(torch.from_numpy(m.b_q.astype(np.int16)))
        model.b_phase.copy_(torch.from_numpy(m.b_phase.astype(np.int32)))
        model.c_q.copy_(torch.from_numpy(m.c_q.astype(np.int8)))
        model.k_q.copy_(torch.from_numpy(m.k_q.astype(np.int32)))
        model.max_range_mm.copy_(torch.from_numpy(m.max_range_mm.astype(np.int32)))
        model.score_scale.fill_(float(m.score_scale))
        return model

    def to_fixed(self, version: int = 0) -> FixedPointNavHD:
        """The blob's arrays; ValueError for values no blob can hold (a hand-made checkpoint)."""
        b_phase = self.b_phase.numpy()
        mx = self.max_range_mm.numpy()
        if np.any((b_phase < 0) | (b_phase > 0xFFFF)) or np.any((mx < 1) | (mx > RANGE_MAX_MM)):
            raise ValueError("b_phase or max_range_mm outside what a blob holds")
        return FixedPointNavHD(int(version), self.shift, float(self.score_scale),
                               mx.astype(np.uint16), self.b_q.numpy().astype(np.int16),
                               b_phase.astype(np.uint16), self.c_q.numpy().astype(np.int8),
                               self.k_q.numpy().astype(np.int32), self.fine_start,
                               self.fine_shift)

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        m = self.to_fixed()
        obs = np.clip(s.detach().cpu().numpy().astype(np.float64), 0.0, 1.0)
        mm = np.rint(obs * m.max_range_mm.astype(np.float64)).astype(np.int64)
        scores, _ = infer(m, normalize_q15(mm, m.max_range_mm))
        return torch.from_numpy(scores.astype(np.float64) * float(np.float32(m.score_scale)))
