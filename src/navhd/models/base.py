"""The interface every registry model shares (see `navhd.models`)."""
from __future__ import annotations

from typing import Any

from torch import nn


class Model(nn.Module):
    """Base of the registry models: observations [N, input_dim] in [0, 1] -> scores [N, k].

    Attributes:
        name: the registry name; set by `navhd.models.build` (absent on a model constructed
            directly).
        hyper: every constructor argument, so `build(name, **hyper)` rebuilds the model.
        d, k: sensors and actions.
        history: consecutive sensor frames one observation holds (more than 1 only for
            `navhd-perm`).
        gradient_free: True when the memories are updated in closed form (`q_update`,
            `class_update`), not by an optimizer.
        supports_rl: False for a model with no Q-learning rule.
        trainable: False for a model no trainer can fit (`navhd-fixed`).
    """

    name: str
    hyper: dict[str, Any]
    d: int
    k: int
    history: int = 1
    gradient_free: bool = False
    supports_rl: bool = True
    trainable: bool = True

    @property
    def input_dim(self) -> int:
        """Observation width: `d` sensors times `history` frames."""
        return self.d * self.history
