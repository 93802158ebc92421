"""The ReactHD baseline: a fixed cos encoder and an action memory updated in closed form."""
from __future__ import annotations

import math

import torch

from navhd.models.base import Model


class ReactHD(Model):
    """ReactHD / QHD-style HD Q-learner.

    h = cos(B s + b), B ~ N(0, sigma^2), b ~ U[0, 2 pi] (both fixed); scores = M h. The action
    memory M is a buffer, never touched by an optimizer; the learners call `q_update` (RL) or
    `class_update` (imitation) instead of backpropagating.

    Args:
        n: hypervector length (5000, or 10000 for `reacthd-qual`).
        d, k: sensors and actions.
        sigma: standard deviation of B.
        hd_lr: step size of the memory updates. The updates divide by n so that one step moves a
            score by about hd_lr / 2 of its error whatever n is (|h|^2 is about n / 2).

    Shapes:
        forward: s [N, d] -> scores [N, k]; encode: s [N, d] -> h [N, n].
    """

    history = 1
    gradient_free = True
    # buffers (register_buffer), declared for the type checker
    B: torch.Tensor
    b: torch.Tensor
    M: torch.Tensor

    def __init__(
        self, n: int = 5000, d: int = 8, k: int = 4, sigma: float = 1.0, hd_lr: float = 0.5
    ) -> None:
        super().__init__()
        self.hyper = {"n": n, "d": d, "k": k, "sigma": sigma, "hd_lr": hd_lr}
        self.n, self.d, self.k, self.hd_lr = n, d, k, hd_lr
        self.register_buffer("B", torch.randn(n, d) * sigma)
        self.register_buffer("b", torch.rand(n) * (2 * math.pi))
        self.register_buffer("M", torch.zeros(k, n))

    @property
    def input_dim(self) -> int:
        return self.d

    def encode(self, s: torch.Tensor) -> torch.Tensor:
        return torch.cos(s @ self.B.T + self.b)

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return self.encode(s) @ self.M.T

    @torch.no_grad()
    def q_update(self, obs: torch.Tensor, actions: torch.Tensor, targets: torch.Tensor) -> float:
        """One QHD step on a batch: M[a] += lr (y - Q(s, a)) h / n, averaged over the batch.

        Returns the mean squared error before the step (for logging).
        """
        h = self.encode(obs)
        q = (h * self.M[actions]).sum(dim=1)
        err = targets - q
        step = (self.hd_lr / (self.n / 2)) * err[:, None] * h / obs.shape[0]
        self.M.index_add_(0, actions, step * self.k)
        return float((err * err).mean())

    @torch.no_grad()
    def class_update(self, obs: torch.Tensor, labels: torch.Tensor) -> float:
        """One OnlineHD-style step: pull M[y] toward h and push the others away, weighted by how
        wrong the softmax of the scores is (M += lr (onehot - p)^T h / n). Returns the mean
        cross-entropy before the step."""
        h = self.encode(obs)
        logits = h @ self.M.T
        p = torch.softmax(logits, dim=1)
        onehot = torch.nn.functional.one_hot(labels, self.k).to(p.dtype)
        self.M += (self.hd_lr / (self.n / 2)) * (onehot - p).T @ h / obs.shape[0] * self.k
        return float(torch.nn.functional.cross_entropy(logits, labels))
