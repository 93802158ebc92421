"""The binarized LDC baseline: `navhd.models.ldc.LDC` with LDC's sign activations.

LDC (Duan et al., "LDC: a brain-inspired low-dimensional computing classifier for inference on
tiny devices") is a binary model: value vectors, feature vectors, the sample vector and the
class vectors are all in {-1, +1}, so inference is XOR and popcount. It is trained like a binary
neural network: sign in the forward pass, a straight-through estimator (STE) in the backward
pass, float latent weights kept for the optimizer. `LDC` (registered "ldc") is the float
relaxation of that model; this one (registered "ldc-bin") puts the signs back, with the same
latent parameters and initialization, so the two differ only in the binarization.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from navhd.models.ldc import LDC


class _SignSTE(torch.autograd.Function):
    """sign(x) forward (0 -> +1), the clipped identity grad * 1{|x| <= 1} backward."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(x)
        # ties go to +1 so the output is always binary (torch.sign(0) is 0); with an even
        # number of sensors the bundle ties often
        return torch.where(x >= 0, 1.0, -1.0).to(x.dtype)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        (x,) = ctx.saved_tensors
        return grad * (x.abs() <= 1).to(grad.dtype)


def sign_ste(x: torch.Tensor) -> torch.Tensor:
    """Binarize to {-1, +1} with the straight-through estimator of Hubara et al. (BNN).

    Shapes:
        x: any -> the same shape, values in {-1, +1}.
    """
    return _SignSTE.apply(x)


class LDCBin(LDC):
    """Binary LDC: S = sign(sum_i sign(F_i) * sign(V(s_i))), Q = alpha * sign(C) S.

    V, F and C are LDC's (`navhd.models.ldc.LDC`), every one binarized by `sign_ste` in the
    forward pass. V and F are signed after their tanh, and C after a tanh too: the clipped STE
    stops updating a latent weight once it leaves [-1, 1], and binary networks avoid that by
    clipping the latent weights after each optimizer step (BinaryConnect), which the DQN
    trainer has no hook for; tanh keeps the latent's sign, and its gradient fades but never
    stops. The bundle is signed as well (LDC's sample vector is binary; ties to +1), divided
    by d first so the clip of the STE does not stop its gradient.

    The similarity sign(C) S is an integer in [-n, n] with spread sqrt(n) for unrelated
    vectors. It is multiplied by a learned scalar alpha (initialized to 1/sqrt(n), so the
    initial Q-values have unit spread, the scale the Huber loss's delta of 1 assumes): a fixed
    1/sqrt(n) would cap |Q| at sqrt(n) = 16 for n = 256, while this task's returns reach about
    +-100 (reward +1 a step at gamma 0.99, -100 for a collision). The classifier LDC needs no
    such scale (a softmax is indifferent to it), a Q-function does.

    Args:
        n: hypervector length; d, k: sensors and actions; value_hidden: width of V's hidden layer.

    Shapes:
        forward: s [N, d] -> scores [N, k]; encode: s [N, d] -> sample hypervector [N, n] in
        {-1, +1}.
    """

    def __init__(self, n: int = 256, d: int = 8, k: int = 4, value_hidden: int = 32) -> None:
        super().__init__(n=n, d=d, k=k, value_hidden=value_hidden)
        self.scale = nn.Parameter(torch.tensor(1.0 / math.sqrt(n)))

    def values(self, s: torch.Tensor) -> torch.Tensor:
        """Binary value hypervectors: s [N, d] -> [N, d, n] in {-1, +1}."""
        return sign_ste(self.value_net(s.unsqueeze(-1)))

    def features(self) -> torch.Tensor:
        """Binary feature hypervectors, one per sensor: [d, n] in {-1, +1}."""
        return sign_ste(torch.tanh(self.F))

    def classes(self) -> torch.Tensor:
        """Binary class hypervectors, one per action: [k, n] in {-1, +1}."""
        return sign_ste(torch.tanh(self.C))

    def encode(self, s: torch.Tensor) -> torch.Tensor:
        bundle = (self.features() * self.values(s)).sum(dim=1)  # bind, then bundle: [N, n]
        return sign_ste(bundle / self.d)

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return self.scale * (self.encode(s) @ self.classes().T)
