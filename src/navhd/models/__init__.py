"""The model registry: every policy network shares one interface.

Each model is a `Model` (an `nn.Module`, navhd.models.base) mapping observations `[N, d]` in
[0, 1] to scores `[N, k]` (Q-values for reinforcement learning, class logits for imitation).
`build(name, n=..., d=..., k=...)` makes one by the name the CLI and the experiments use.

Every model also carries:
- `name` (its registry name) and `hyper` (every constructor argument, so a checkpoint can rebuild
  it with `build(name, **hyper)`);
- `history` (how many consecutive sensor frames one observation holds; 1 except `navhd-perm`);
- `gradient_free` (True for ReactHD and OnlineHD, whose memories are updated in closed form,
  not by an optimizer);
- `supports_rl` (False for `onlinehd`, an imitation baseline with no Q-learning rule, and
  `navhd-fixed`);
- `trainable` (False only for `navhd-fixed`, the firmware's integer model read back from the
  robot, navhd.models.fixed: evaluated and run, never trained).

Example:
    >>> model = build("navhd", n=256, d=8, k=4)
    >>> model(torch.rand(5, 8)).shape
    torch.Size([5, 4])
"""
from __future__ import annotations

from typing import Any

from torch import nn

from navhd.models.base import Model
from navhd.models.dnn import DNN
from navhd.models.fixed import NavHDFixed
from navhd.models.ldc import LDC
from navhd.models.ldc_bin import LDCBin
from navhd.models.navhd import NavHD, NavHDNoTrig, NavHDPerm
from navhd.models.onlinehd import OnlineHDBaseline
from navhd.models.reacthd import ReactHD

__all__ = ["DNN", "LDC", "LDCBin", "MODELS", "Model", "NavHD", "NavHDFixed", "NavHDNoTrig",
           "NavHDPerm", "OnlineHDBaseline", "ReactHD", "build", "rl_models", "trainable_models"]

# registry name -> (class, defaults that differ from the class's own)
MODELS: dict[str, tuple[type[Model], dict[str, Any]]] = {
    "navhd": (NavHD, {}),
    "navhd-notrig": (NavHDNoTrig, {}),
    "navhd-perm": (NavHDPerm, {}),
    "dnn": (DNN, {}),
    "dnn-qual": (DNN, {"hidden": (512, 256, 128, 64)}),
    "reacthd": (ReactHD, {"n": 5000}),
    "reacthd-qual": (ReactHD, {"n": 10000}),
    "ldc": (LDC, {}),
    "ldc-bin": (LDCBin, {}),
    "onlinehd": (OnlineHDBaseline, {}),
    "navhd-fixed": (NavHDFixed, {}),
}


def build(name: str, **hyper: Any) -> Model:
    """Make a model by registry name.

    Args:
        name: one of `MODELS` (e.g. "navhd", "dnn", "reacthd").
        **hyper: constructor arguments: `d` (sensors), `k` (actions), `n` (hypervector length)
            and the model's own (e.g. `sigma` for NavHD, `dropout` for the DNN). Unknown keys are
            an error, so a typo in `--set` does not pass silently.
    """
    if name not in MODELS:
        raise KeyError(f"unknown model {name!r}; known: {', '.join(sorted(MODELS))}")
    cls, defaults = MODELS[name]
    merged = {**defaults, **hyper}
    try:
        model = cls(**merged)
    except TypeError as exc:
        raise TypeError(f"model {name!r}: {exc}") from None
    model.name = name
    return model


def rl_models() -> list[str]:
    """Registry names the DQN trainer accepts."""
    return sorted(name for name, (cls, _) in MODELS.items() if cls.supports_rl)


def trainable_models() -> list[str]:
    """Registry names `navhd train` accepts (all but the read-back firmware model)."""
    return sorted(name for name, (cls, _) in MODELS.items() if cls.trainable)


def param_count(model: nn.Module) -> int:
    """Learned parameters plus buffers (ReactHD's memory is a buffer, but it is the model)."""
    return sum(p.numel() for p in model.parameters()) + sum(b.numel() for b in model.buffers())

