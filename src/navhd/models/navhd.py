"""NavHD (paper section III-A) and its two encoder ablations (Fig. 4d)."""
from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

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

    Two options shape the model for early termination (docs/EARLY_TERMINATION.md, issue 16), both
    off by default (the paper's model, bit for bit):
    - an envelope: Q(s, a) = sum_j h_j w_j C_aj with w_j = exp(-j / envelope_tau) fixed, so the
      later dimensions can move the scores less and less (`action_memory` is w C, what a
      firmware export must quantize; `folded` is the plain model with it); or, with
      advantage_tau instead, the same envelope on C's differences between actions only,
      C_aj = m_j + w_j (C_aj - m_j) with m_j = mean_a C_aj: the part common to every action
      (the state's value, which no argmax reads) keeps all n dimensions;
    - a prefix loss: while training with gradients, prefix_ce times the mean over the prefixes
      m = prefix_dims, 2 prefix_dims, ... < n of the cross-entropy between the scores known
      after m dimensions (`prefix_scores`) divided by prefix_temp and the full model's argmax
      (held fixed), added to whatever loss the scores reach (`AddAuxiliaryLoss`).
    A NavHD with either on is `shaped`: the closed-form update of `navhd_fast` knows the plain
    loss only, so DQN leaves a shaped model to autograd.

    Args:
        n: hypervector length.
        d: number of sensors (observation width).
        k: number of actions.
        sigma: standard deviation of B's initialization; it sets how fast h varies with s.
        envelope_tau: the envelope's decay in dimensions; 0: no envelope.
        advantage_tau: the same on C's differences between actions only; 0: off.
        prefix_ce: weight of the prefix loss; 0: off.
        prefix_dims: the shortest prefix of the prefix loss.
        prefix_temp: the prefix loss's temperature, in score units (about the action margins).

    Shapes:
        forward: s [N, d] -> scores [N, k]; encode: s [N, d] -> h [N, n].
    """

    history = 1
    gradient_free = False

    def __init__(self, n: int = 256, d: int = 8, k: int = 4, sigma: float = 1.0,
                 envelope_tau: float = 0.0, prefix_ce: float = 0.0, prefix_dims: int = 64,
                 prefix_temp: float = 0.1, advantage_tau: float = 0.0) -> None:
        super().__init__()
        self.hyper = {"n": n, "d": d, "k": k, "sigma": sigma}
        self.n, self.d, self.k = n, d, k
        self.B = nn.Parameter(torch.randn(n, d) * sigma)
        self.b = nn.Parameter(torch.rand(n) * (2 * math.pi))
        self.C = nn.Parameter(torch.empty(k, n))
        nn.init.kaiming_uniform_(self.C, a=math.sqrt(5))
        if min(envelope_tau, advantage_tau, prefix_ce) < 0 or prefix_temp <= 0:
            raise ValueError("envelope_tau, advantage_tau and prefix_ce must be >= 0, "
                             "prefix_temp > 0")
        if envelope_tau and advantage_tau:
            raise ValueError("envelope_tau or advantage_tau, not both")
        # the options enter `hyper` only when on, so a plain model's checkpoint is as before
        envelope = None
        self.advantage_only = bool(advantage_tau)
        for key, tau in (("envelope_tau", envelope_tau), ("advantage_tau", advantage_tau)):
            if tau:
                self.hyper[key] = tau
                envelope = torch.exp(-torch.arange(n, dtype=torch.float32) / tau)
        self.envelope: torch.Tensor | None
        self.register_buffer("envelope", envelope, persistent=False)  # fixed, not saved
        self.prefix_ce, self.prefix_temp = prefix_ce, prefix_temp
        self.prefixes: list[int] = []
        if prefix_ce:
            if not 0 < prefix_dims < n:
                raise ValueError(f"prefix_dims must be in 1..{n - 1}, got {prefix_dims}")
            self.hyper.update(prefix_ce=prefix_ce, prefix_dims=prefix_dims,
                              prefix_temp=prefix_temp)
            m = prefix_dims
            while m < n:
                self.prefixes.append(m)
                m *= 2

    @property
    def input_dim(self) -> int:
        return self.d * self.history

    def encode(self, s: torch.Tensor) -> torch.Tensor:
        # cos(x + b) sin(x) = (sin(2x + b) - sin(b)) / 2: one [N, n] sine instead of a sine and
        # a cosine (the firmware uses the same identity), equal to equation (1) up to rounding.
        x2 = torch.addmm(self.b, s, self.B.T, alpha=2.0)
        return 0.5 * (torch.sin(x2) - torch.sin(self.b))

    @property
    def shaped(self) -> bool:
        """An early-termination option is on: the scores are not plain h . C."""
        return self.envelope is not None or bool(self.prefixes)

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        if not self.shaped:
            return self.encode(s) @ self.C.T
        h = self.encode(s)
        scores = h @ self.action_memory().T
        if self.prefixes and self.training and torch.is_grad_enabled():
            scores = AddAuxiliaryLoss.apply(scores, self.prefix_loss(h, scores))
        return scores

    def action_memory(self) -> torch.Tensor:
        """[k, n]: the C the scores use: w C with the envelope, m + w (C - m) with the
        advantage envelope (m the mean over actions), C without."""
        if self.envelope is None:
            return self.C
        if self.advantage_only:
            common = self.C.mean(dim=0, keepdim=True)
            return common + (self.C - common) * self.envelope
        return self.C * self.envelope

    def prefix_scores(self, h: torch.Tensor, m: int) -> torch.Tensor:
        """[N, k]: what is known of the scores after the first m dimensions, the later ones'
        variable part (sin(2 B s + b) / 2, zero on average) left out: Q minus
        sum_{j >= m} C_aj sin(2 B_j s + b_j) / 2, given h [N, n]."""
        c = self.action_memory()
        constant = -0.5 * torch.sin(self.b[m:])
        return h[:, :m] @ c[:, :m].T + constant @ c[:, m:].T

    def prefix_loss(self, h: torch.Tensor, scores: torch.Tensor) -> torch.Tensor:
        """prefix_ce times the mean over the prefixes of the cross-entropy of
        prefix_scores / prefix_temp against argmax(scores) (held fixed)."""
        target = scores.detach().argmax(dim=1)
        terms = [F.cross_entropy(self.prefix_scores(h, m) / self.prefix_temp, target)
                 for m in self.prefixes]
        return self.prefix_ce * torch.stack(terms).mean()

    def folded(self) -> NavHD:
        """The plain model with the same scores: B, b and C = `action_memory()`, for export."""
        with torch.random.fork_rng():  # its throwaway init leaves the caller's stream alone
            plain = NavHD(n=self.n, d=self.d, k=self.k, sigma=self.hyper["sigma"])
        with torch.no_grad():
            plain.B.copy_(self.B)
            plain.b.copy_(self.b)
            plain.C.copy_(self.action_memory())
        plain.name = "navhd"
        return plain


class AddAuxiliaryLoss(torch.autograd.Function):
    """Identity on x whose backward also gives `loss` a gradient of 1: the loss is added to any
    loss computed from x, without the trainer knowing of it (the MoE load-balancing loss of
    DeepSeek-MoE is added the same way)."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor, loss: torch.Tensor) -> torch.Tensor:
        ctx.loss_shape = loss.shape
        return x.view_as(x)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return grad, grad.new_ones(ctx.loss_shape)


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
