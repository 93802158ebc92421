"""NavHD (paper section III-A) and its two encoder ablations (Fig. 4d)."""
from __future__ import annotations

import math

import torch
from torch import nn

from navhd.models.base import Model


class NavHD(Model):
    """The NavHD classifier: a learned trigonometric HD encoder and an action memory.

    Equations (1)-(4):
        h = cos(B s + b) * sin(B s)          (1)  encode, h in [-1, 1]^n
        sim(h, c_a) = h . c_a                (2)
        a = argmax_a sim(h, c_a)             (3)
        Q(s, a) = sim(phi(s), c_a)           (4)

    B ~ N(0, sigma^2), b ~ U[0, 2 pi], C Kaiming-uniform (a = sqrt(5), like `nn.Linear`); all three
    are learned by backpropagation.

    Args:
        n: hypervector length.
        d: number of sensors (observation width).
        k: number of actions.
        sigma: standard deviation of B's initialization; it sets how fast h varies with s.

    Shapes:
        forward: s [N, d] -> scores [N, k]; encode: s [N, d] -> h [N, n].
    """

    history = 1
    gradient_free = False

    def __init__(self, n: int = 256, d: int = 8, k: int = 4, sigma: float = 1.0) -> None:
        super().__init__()
        self.hyper = {"n": n, "d": d, "k": k, "sigma": sigma}
        self.n, self.d, self.k = n, d, k
        self.B = nn.Parameter(torch.randn(n, d) * sigma)
        self.b = nn.Parameter(torch.rand(n) * (2 * math.pi))
        self.C = nn.Parameter(torch.empty(k, n))
        nn.init.kaiming_uniform_(self.C, a=math.sqrt(5))

    @property
    def input_dim(self) -> int:
        return self.d * self.history

    def encode(self, s: torch.Tensor) -> torch.Tensor:
        # cos(x + b) sin(x) = (sin(2x + b) - sin(b)) / 2: one [N, n] sine instead of a sine and
        # a cosine (the firmware uses the same identity), equal to equation (1) up to rounding.
        x2 = torch.addmm(self.b, s, self.B.T, alpha=2.0)
        return 0.5 * (torch.sin(x2) - torch.sin(self.b))

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return self.encode(s) @ self.C.T


class NavHDNoTrig(NavHD):
    """Ablation without the trigonometric activation: h = B s + b, so the model is linear in s."""

    def encode(self, s: torch.Tensor) -> torch.Tensor:
        return s @ self.B.T + self.b


class NavHDPerm(NavHD):
    """Ablation whose encoder also binds the history of sensor values by permutation (Fig. 4d).

    One observation holds `history` frames, newest first: s = [s_t, s_{t-1}, ..., s_{t-H+1}],
    each of width d. Each frame is encoded by equation (1) with the same B, b; frame j is
    permuted j times (rho = cyclic shift by one) and the frames are bound (multiplied):
        h = phi(s_t) * rho(phi(s_{t-1})) * ... * rho^{H-1}(phi(s_{t-H+1}))
    The learners stack the frames (`navhd.frames.FrameStacker`), so replay stays Markov.

    Shapes:
        forward: s [N, d * history] -> scores [N, k].
    """

    def __init__(
        self, n: int = 256, d: int = 8, k: int = 4, sigma: float = 1.0, history: int = 3
    ) -> None:
        if history < 1:
            raise ValueError(f"history must be >= 1, got {history}")
        super().__init__(n=n, d=d, k=k, sigma=sigma)
        self.hyper["history"] = history
        self.history = history

    def encode(self, s: torch.Tensor) -> torch.Tensor:
        frames = s.reshape(s.shape[0], self.history, self.d)
        h = super().encode(frames[:, 0])
        for j in range(1, self.history):
            h = h * torch.roll(super().encode(frames[:, j]), shifts=j, dims=1)
        return h
