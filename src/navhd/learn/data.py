"""The one data interface both learners read.

- `ImitationData`: (observation, action) pairs for supervised training.
- `TransitionArrays`: (s, a, r, s', terminated, truncated) for off-policy RL; a batch of any size.

Types only, so everything that makes or reads data can import them (`navhd.bags` too): the
adapters that fill them live beside, `files.py` (`.npz` and rosbag2 recordings) and
`rollouts.py` (a demonstrator in a live environment; the DQN loop fills its own).
`navhd_msgs/Transition` messages map field for field onto `TransitionArrays`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


class DataError(ValueError):
    """Data that cannot be trained on; the message says which array and why."""


def check_obs_array(obs: np.ndarray, name: str = "obs", width: int | None = None) -> np.ndarray:
    """Observations as float32 [N, d], finite and in [0, 1]; anything else is a DataError."""
    arr = np.asarray(obs, dtype=np.float32)
    if arr.ndim != 2:
        raise DataError(f"{name} must be 2-D [N, d], got shape {list(arr.shape)}")
    if width is not None and arr.shape[1] != width:
        raise DataError(f"{name} has {arr.shape[1]} sensors, expected {width}")
    if not np.isfinite(arr).all():
        bad = int((~np.isfinite(arr)).any(axis=1).sum())
        raise DataError(f"{name} has NaN/Inf in {bad} rows")
    if arr.size and (arr.min() < 0.0 or arr.max() > 1.0):
        raise DataError(
            f"{name} must be normalized to [0, 1], got [{arr.min():.3g}, {arr.max():.3g}]"
        )
    return arr


@dataclass
class ImitationData:
    """(observation, action) pairs.

    Shapes:
        obs [N, d] float32 in [0, 1]; actions [N] int64 in [0, k).
    """

    obs: np.ndarray
    actions: np.ndarray

    def __post_init__(self) -> None:
        self.obs = check_obs_array(self.obs)
        actions = np.asarray(self.actions)
        if actions.ndim != 1 or len(actions) != len(self.obs):
            raise DataError(
                f"actions must be [N={len(self.obs)}], got shape {list(actions.shape)}"
            )
        if actions.size and (not np.issubdtype(actions.dtype, np.integer) or actions.min() < 0):
            raise DataError("actions must be non-negative integers")
        self.actions = actions.astype(np.int64)

    def __len__(self) -> int:
        return len(self.actions)

    def check_actions(self, k: int) -> None:
        if len(self) and int(self.actions.max()) >= k:
            raise DataError(f"action {int(self.actions.max())} out of range for k={k} actions")

    def split(self, test_frac: float, seed: int) -> tuple[ImitationData, ImitationData]:
        """A seeded random split into (train, test)."""
        order = np.random.default_rng(seed).permutation(len(self))
        n_test = int(round(len(self) * test_frac))
        test, train = order[:n_test], order[n_test:]
        return (
            ImitationData(self.obs[train], self.actions[train]),
            ImitationData(self.obs[test], self.actions[test]),
        )

    def split_blocks(self, test_frac: float, blocks: int, seed: int
                     ) -> tuple[ImitationData, ImitationData]:
        """A seeded split by whole stretches of time: the pairs (in recording order) cut into
        `blocks` contiguous blocks, round(blocks * test_frac) of them held out.

        At 5 Hz neighbouring frames are near copies, so a random-frame split tests on frames
        whose twins were trained on; held-out blocks test on moments never seen."""
        if blocks < 2:
            raise ValueError(f"a block split needs at least 2 blocks, got {blocks}")
        bounds = np.linspace(0, len(self), blocks + 1).round().astype(int)
        n_test = max(1, int(round(blocks * test_frac)))
        held = np.random.default_rng(seed).permutation(blocks)[:n_test]
        is_test = np.zeros(len(self), dtype=bool)
        for b in held:
            is_test[bounds[b]:bounds[b + 1]] = True
        return (
            ImitationData(self.obs[~is_test], self.actions[~is_test]),
            ImitationData(self.obs[is_test], self.actions[is_test]),
        )

    @staticmethod
    def concat(parts: Sequence[ImitationData]) -> ImitationData:
        return ImitationData(
            np.concatenate([p.obs for p in parts]), np.concatenate([p.actions for p in parts])
        )


class TransitionArrays(NamedTuple):
    """A batch of transitions.

    Shapes:
        obs [B, d] float32; actions [B] int64; rewards [B] float32; next_obs [B, d] float32;
        terminated [B] bool (no bootstrap); truncated [B] bool (time limit: still bootstraps).
    """

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray

    def validated(self, width: int | None = None) -> TransitionArrays:
        """Checked and cast copies; a DataError names the first bad field."""
        obs = check_obs_array(self.obs, "obs", width)
        next_obs = check_obs_array(self.next_obs, "next_obs", obs.shape[1])
        n = len(obs)
        out = [obs]
        for name, dtype in (("actions", np.int64), ("rewards", np.float32)):
            arr = np.asarray(getattr(self, name))
            if arr.shape != (n,):
                raise DataError(f"{name} must be [{n}], got shape {list(arr.shape)}")
            if not np.isfinite(arr.astype(np.float64)).all():
                raise DataError(f"{name} has NaN/Inf")
            out.append(arr.astype(dtype))
        if len(next_obs) != n:
            raise DataError(f"next_obs has {len(next_obs)} rows, obs has {n}")
        out.append(next_obs)
        for name in ("terminated", "truncated"):
            arr = np.asarray(getattr(self, name))
            if arr.shape != (n,):
                raise DataError(f"{name} must be [{n}], got shape {list(arr.shape)}")
            out.append(arr.astype(bool))
        return TransitionArrays(*out)

    @staticmethod
    def concat(parts: Sequence[TransitionArrays]) -> TransitionArrays:
        return TransitionArrays(*(np.concatenate(f) for f in zip(*parts, strict=True)))
