"""A trained model as a ROS-free policy: observations in, actions and scores out."""
from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from navhd.checkpoint import Checkpoint, load_checkpoint
from navhd.frames import FrameStacker

if TYPE_CHECKING:
    from navhd.models import Model


class Policy:
    """Greedy policy of a checkpointed model, in eval mode under `inference_mode`.

    Args:
        model: a registry model.
        model_name, hyper, layout: as stored in the checkpoint (layout is a plain dict or None).
        checksum: the checkpoint's sha256 hex digest ("" when built from a live model).
        version: a model version number (the policy node sets it from ModelUpdate).

    For `navhd-perm` (history > 1) a single observation [d] is stacked with the previous ones
    the policy saw; call `reset()` at an episode start. Batches must come stacked, [N, d * H].
    """

    def __init__(
        self, model: Model, *, model_name: str | None = None,
        hyper: dict[str, Any] | None = None, layout: dict[str, Any] | None = None,
        checksum: str = "", version: int = 0,
    ) -> None:
        self.model = model.eval()
        self.model_name = model_name or getattr(model, "name", type(model).__name__)
        self.hyper = dict(hyper or getattr(model, "hyper", {}))
        self.layout = layout
        self.checksum = checksum
        self.version = int(version)
        self.num_sensors = int(model.d)
        self.num_actions = int(model.k)
        self.history = int(getattr(model, "history", 1))
        self.input_dim = self.num_sensors * self.history
        self._stacker = FrameStacker(self.history)
        self._stacked = False

    @classmethod
    def from_checkpoint(
        cls, source: str | os.PathLike | bytes | Checkpoint, version: int = 0
    ) -> Policy:
        """Load from a checkpoint path, its bytes (a ModelUpdate's data) or a Checkpoint."""
        ckpt = source if isinstance(source, Checkpoint) else load_checkpoint(source)
        return cls(ckpt.build_model(), model_name=ckpt.model_name, hyper=ckpt.hyper,
                   layout=ckpt.layout, checksum=ckpt.checksum, version=version)

    def reset(self) -> None:
        """Forget the observation history (navhd-perm only)."""
        self._stacked = False

    def _check(self, obs: np.ndarray) -> np.ndarray:
        arr = np.asarray(obs, dtype=np.float32)
        if arr.ndim not in (1, 2):
            raise ValueError(f"observation must be [d] or [N, d], got shape {list(arr.shape)}")
        width = arr.shape[-1]
        expected = self.num_sensors if arr.ndim == 1 else self.input_dim
        if width != expected:
            raise ValueError(f"observation has {width} values, this {self.model_name} model "
                             f"expects {expected}")
        if not np.isfinite(arr).all():
            raise ValueError("observation has NaN/Inf; normalize ranges first (REP 117 +-Inf)")
        if arr.min() < -1e-6 or arr.max() > 1.0 + 1e-6:
            raise ValueError(f"observation outside [0, 1]: [{arr.min():.3g}, {arr.max():.3g}]")
        return arr

    def act(self, obs: np.ndarray) -> tuple[int | np.ndarray, np.ndarray]:
        """Greedy action(s) and the model's scores.

        Shapes:
            obs [d] -> (int, scores [k]);  obs [N, d * history] -> (actions [N], scores [N, k]).
        """
        arr = self._check(obs)
        single = arr.ndim == 1
        if single:
            row = arr[None, :]
            if self.history > 1:
                row = self._stacker.step(row) if self._stacked else self._stacker.reset(row)
                self._stacked = True
            arr = row
        with torch.inference_mode():
            scores = self.model(torch.from_numpy(arr)).numpy()
        actions = scores.argmax(axis=1)
        if single:
            return int(actions[0]), scores[0]
        return actions, scores

    def __call__(self, obs: np.ndarray) -> int | np.ndarray:
        """Just the action(s): a plain `obs -> action` callable for renderers and evaluators."""
        return self.act(obs)[0]
