"""The DNN baseline (paper section V-A): Linear/BatchNorm/LeakyReLU/Dropout."""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from navhd.models.base import Model


class DNN(Model):
    """A multilayer perceptron: hidden sizes 256/128/64 (four Linear layers), batch norm and
    dropout between layers, LeakyReLU activations. `dnn-qual` adds a 512 layer in front.

    The layers are one plain `nn.Sequential` in `self.layers` (Linear, BatchNorm1d, LeakyReLU,
    Dropout, ..., Linear) so the firmware exporter can fold each batch norm into the Linear before
    it.

    Args:
        d: observation width; k: number of actions; hidden: hidden layer sizes;
        dropout: dropout probability; negative_slope: LeakyReLU slope; n: ignored (accepted so
        every model takes the same `n=`, `d=`, `k=` keywords).

    Shapes:
        forward: s [N, d] -> scores [N, k].
    """

    history = 1
    gradient_free = False

    def __init__(
        self,
        n: int | None = None,
        d: int = 8,
        k: int = 4,
        hidden: Sequence[int] = (256, 128, 64),
        dropout: float = 0.1,
        negative_slope: float = 0.01,
    ) -> None:
        super().__init__()
        hidden = tuple(int(h) for h in hidden)
        self.hyper = {
            "d": d, "k": k, "hidden": list(hidden), "dropout": dropout,
            "negative_slope": negative_slope,
        }
        self.d, self.k = d, k
        layers: list[nn.Module] = []
        width = d
        for h in hidden:
            layers += [
                nn.Linear(width, h), nn.BatchNorm1d(h), nn.LeakyReLU(negative_slope),
                nn.Dropout(dropout),
            ]
            width = h
        layers.append(nn.Linear(width, k))
        self.layers = nn.Sequential(*layers)

    @property
    def input_dim(self) -> int:
        return self.d

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return self.layers(s)
