"""The LDC baseline (low-dimensional computing): a learned value encoder bound with learned
feature hypervectors, trained end to end with NavHD's loss-based training."""
from __future__ import annotations

import math

import torch
from torch import nn

from navhd.models.base import Model


class LDC(Model):
    """LDC: h = sum_i F_i * V(s_i) / sqrt(d), scores = C h.

    V is a small network shared by all sensors mapping one value in [0, 1] to a value
    hypervector in [-1, 1]^n; F_i (one per sensor) are learned feature hypervectors squashed by
    tanh. Both are bound by element-wise multiplication and bundled by summation, the HDC
    record encoding with every codebook learned.

    Args:
        n: hypervector length; d, k: sensors and actions; value_hidden: width of V's hidden layer.

    Shapes:
        forward: s [N, d] -> scores [N, k]; encode: s [N, d] -> h [N, n].
    """

    history = 1
    gradient_free = False

    def __init__(self, n: int = 256, d: int = 8, k: int = 4, value_hidden: int = 32) -> None:
        super().__init__()
        self.hyper = {"n": n, "d": d, "k": k, "value_hidden": value_hidden}
        self.n, self.d, self.k = n, d, k
        self.value_net = nn.Sequential(
            nn.Linear(1, value_hidden), nn.Tanh(), nn.Linear(value_hidden, n), nn.Tanh()
        )
        self.F = nn.Parameter(torch.randn(d, n))
        self.C = nn.Parameter(torch.empty(k, n))
        nn.init.kaiming_uniform_(self.C, a=math.sqrt(5))

    @property
    def input_dim(self) -> int:
        return self.d

    def encode(self, s: torch.Tensor) -> torch.Tensor:
        values = self.value_net(s.unsqueeze(-1))  # [N, d, n]
        return (torch.tanh(self.F) * values).sum(dim=1) / math.sqrt(self.d)

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return self.encode(s) @ self.C.T
