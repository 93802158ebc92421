"""The OnlineHD imitation baseline, from torchhd (PyPI `torch-hd`)."""
from __future__ import annotations

import torch
from torch.nn import functional as F

from navhd.models.base import Model


class OnlineHDBaseline(Model):
    """torchhd's `OnlineHD` classifier behind the registry interface (imitation only).

    A fixed sinusoid random-projection encoder and class prototypes; scores are cosine
    similarities in [-1, 1]. `class_update` is torchhd's single-pass `add_online` rule (only
    mispredicted samples move the prototypes). It has no Q-learning rule, so the DQN trainer
    refuses it (`supports_rl = False`). torchhd is imported here, not at package import, so a
    missing torchhd breaks only this model.

    Args:
        n: hypervector length; d, k: sensors and actions; lr: OnlineHD's learning rate.

    Shapes:
        forward: s [N, d] -> scores [N, k].
    """

    history = 1
    gradient_free = True
    supports_rl = False

    def __init__(self, n: int = 10000, d: int = 8, k: int = 4, lr: float = 0.035) -> None:
        super().__init__()
        from torchhd.classifiers import OnlineHD

        self.hyper = {"n": n, "d": d, "k": k, "lr": lr}
        self.n, self.d, self.k, self.lr = n, d, k, lr
        self.hd = OnlineHD(d, n, k, lr=lr)

    @property
    def input_dim(self) -> int:
        return self.d

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return self.hd(s)

    @torch.no_grad()
    def class_update(self, obs: torch.Tensor, labels: torch.Tensor) -> float:
        """One OnlineHD step on a minibatch; returns the cross-entropy of the scores before."""
        encoded = self.hd.encoder(obs)
        loss = float(F.cross_entropy(self.hd.model(encoded), labels))
        self.hd.model.add_online(encoded, labels, lr=self.lr)
        return loss
