"""What a model's hyperparameters may be, checked before a model is built from untrusted input.

A checkpoint can arrive from anywhere (a file, a ModelUpdate on the network). Its `hyper` dict
decides how much memory `build()` allocates, so it is checked first: only the constructor's own
keys, each of its type, inside bounds that fit the robot (at most 128 sensors, the navhd_msgs
bound; exactly 4 actions, the primitive set of navhd_msgs/Action; hypervectors of at most 100,000
dimensions, ten times ReactHD-qual's), and then the shapes the model would have are computed
from those numbers alone (`expected_shapes`), for the checkpoint's tensors to be compared with.
"""

from __future__ import annotations

import inspect
import math
from typing import Any

from navhd.actions import NUM_ACTIONS

MAX_SENSORS = 128  # navhd_msgs/SensorLayout.MAX_SENSORS
MAX_DIMENSIONS = 100_000
MAX_HIDDEN = 4096
MAX_LAYERS = 8
MAX_HISTORY = 16

# integer hyperparameters: inclusive bounds
INT_BOUNDS: dict[str, tuple[int, int]] = {
    "n": (1, MAX_DIMENSIONS),
    "d": (1, MAX_SENSORS),
    "k": (NUM_ACTIONS, NUM_ACTIONS),
    "history": (1, MAX_HISTORY),
    "value_hidden": (1, MAX_HIDDEN),
    # navhd-fixed (the firmware's blob): fixed_point's shift and fine part
    "shift": (0, 16),
    "fine_start": (0, MAX_DIMENSIONS),
    "fine_shift": (0, 8),
    "prefix_dims": (1, MAX_DIMENSIONS),  # NavHD's prefix loss
}
# float hyperparameters: inclusive bounds
FLOAT_BOUNDS: dict[str, tuple[float, float]] = {
    "sigma": (1e-6, 1e3),
    "dropout": (0.0, 0.99),
    "negative_slope": (0.0, 1.0),
    "lr": (0.0, 10.0),
    "hd_lr": (0.0, 10.0),
    # NavHD's early-termination options (0: off)
    "envelope_tau": (0.0, 1e6),
    "advantage_tau": (0.0, 1e6),
    "prefix_ce": (0.0, 1e3),
    "prefix_temp": (1e-6, 1e3),
}


class HyperError(ValueError):
    """Hyperparameters that no model may be built from."""


def check_hyper(cls: type, defaults: dict[str, Any], hyper: Any) -> dict[str, Any]:
    """The merged constructor arguments for `cls`, or HyperError naming the first problem."""
    if not isinstance(hyper, dict) or not all(isinstance(k, str) for k in hyper):
        raise HyperError(f"hyper must be a dict of names, got {type(hyper).__name__}")
    params = {name: p for name, p in inspect.signature(cls).parameters.items()
              if name != "self"}
    unknown = sorted(set(hyper) - set(params))
    if unknown:
        raise HyperError(f"{cls.__name__} takes no hyperparameter {unknown} "
                         f"(it takes {list(params)})")
    own = {name: p.default for name, p in params.items() if p.default is not p.empty}
    merged = {**own, **defaults, **hyper}
    for key, value in merged.items():
        if key in INT_BOUNDS:
            if value is None and key == "n":  # the DNN's n is unused
                continue
            low, high = INT_BOUNDS[key]
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise HyperError(f"{key} must be an integer in [{low}, {high}], got {value!r}")
        elif key in FLOAT_BOUNDS:
            low_f, high_f = FLOAT_BOUNDS[key]
            if (isinstance(value, bool) or not isinstance(value, int | float)
                    or not math.isfinite(value) or not low_f <= value <= high_f):
                raise HyperError(f"{key} must be a number in [{low_f}, {high_f}], got {value!r}")
        elif key == "hidden":
            if (not isinstance(value, list | tuple) or not 1 <= len(value) <= MAX_LAYERS
                    or not all(isinstance(h, int) and not isinstance(h, bool)
                               and 1 <= h <= MAX_HIDDEN for h in value)):
                raise HyperError(f"hidden must be 1..{MAX_LAYERS} layer widths in "
                                 f"[1, {MAX_HIDDEN}], got {value!r}")
        else:
            raise HyperError(f"hyperparameter {key!r} of {cls.__name__} has no stated bounds")
    return merged


def expected_shapes(cls: type, merged: dict[str, Any]) -> dict[str, tuple[int, ...]]:
    """Parameter and buffer shapes `cls(**merged)` would have, computed without building it.

    Written out per architecture because building costs what is being guarded against, and
    torch's `meta` device (which allocates nothing) pulls in torch._dynamo and sympy, ~17 s on
    first use here. `test_checkpoint_validation` checks these against real builds.
    """
    from navhd.models.dnn import DNN
    from navhd.models.fixed import NavHDFixed
    from navhd.models.ldc import LDC
    from navhd.models.ldc_bin import LDCBin
    from navhd.models.navhd import NavHD
    from navhd.models.onlinehd import OnlineHDBaseline
    from navhd.models.reacthd import ReactHD

    d, k = int(merged["d"]), int(merged["k"])
    if issubclass(cls, DNN):  # the DNN has no hypervector: its n is unused
        return _dnn_shapes(d, k, [int(h) for h in merged["hidden"]])
    n = int(merged["n"])
    if issubclass(cls, NavHDFixed):
        fine_start = int(merged["fine_start"])
        if n % 4 or d % 2 or d > 16 or fine_start % 4 or fine_start > n:
            raise HyperError(f"no firmware blob has n={n}, d={d}, fine_start={fine_start} "
                             f"(n % 4 == 0, even d <= 16, fine_start a multiple of 4 <= n)")
        return {"b_q": (n, d), "b_phase": (n,), "c_q": (k - 1, n), "k_q": (k - 1,),
                "max_range_mm": (d,), "score_scale": ()}
    if issubclass(cls, NavHD):  # NavHDNoTrig and NavHDPerm too: B sees one frame
        return {"B": (n, d), "b": (n,), "C": (k, n)}
    if issubclass(cls, ReactHD):
        return {"B": (n, d), "b": (n,), "M": (k, n)}
    if issubclass(cls, LDC):  # LDCBin too, plus its similarity scale
        h = int(merged["value_hidden"])
        shapes = {"F": (d, n), "C": (k, n), "value_net.0.weight": (h, 1),
                  "value_net.0.bias": (h,), "value_net.2.weight": (n, h), "value_net.2.bias": (n,)}
        return {**shapes, "scale": ()} if issubclass(cls, LDCBin) else shapes
    if issubclass(cls, OnlineHDBaseline):
        return {"hd.encoder.weight": (n, d), "hd.encoder.bias": (1, n),
                "hd.model.weight": (k, n)}
    raise HyperError(f"no shape rule for {cls.__name__}")


def _dnn_shapes(d: int, k: int, hidden: list[int]) -> dict[str, tuple[int, ...]]:
    """navhd.models.dnn.DNN: per hidden layer Linear, BatchNorm1d, LeakyReLU, Dropout."""
    shapes: dict[str, tuple[int, ...]] = {}
    width = d
    for i, h in enumerate(hidden):
        lin, bn = f"layers.{4 * i}", f"layers.{4 * i + 1}"
        shapes.update({f"{lin}.weight": (h, width), f"{lin}.bias": (h,),
                       f"{bn}.weight": (h,), f"{bn}.bias": (h,),
                       f"{bn}.running_mean": (h,), f"{bn}.running_var": (h,),
                       f"{bn}.num_batches_tracked": ()})
        width = h
    last = f"layers.{4 * len(hidden)}"
    shapes.update({f"{last}.weight": (k, width), f"{last}.bias": (k,)})
    return shapes
