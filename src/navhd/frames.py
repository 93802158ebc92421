"""Frame stacking: the last few observations as one model input (the `navhd-perm` history).

The policy node and the learners stack frames with the same object, so what a model saw in
training is what it sees on the robot.
"""

from __future__ import annotations

import numpy as np


class FrameStacker:
    """Stacks the last `history` observations of each env, newest first, for `navhd-perm`.

    After a reset the history is filled with the first observation, so every stacked row is
    well defined. With history 1 it passes observations through unchanged.

    Shapes:
        reset(obs [E, d]) -> [E, d * history]; step(obs [E, d], reset_mask [E]) -> same.
    """

    def __init__(self, history: int) -> None:
        self.history = history
        self._frames: np.ndarray | None = None

    def reset(self, obs: np.ndarray) -> np.ndarray:
        if self.history == 1:
            return obs
        self._frames = np.repeat(obs[:, None, :], self.history, axis=1)
        return self._frames.reshape(len(obs), -1).copy()

    def _history(self) -> np.ndarray:
        if self._frames is None:
            raise RuntimeError("FrameStacker: reset() must come before step() and peek()")
        return self._frames

    def peek(self, obs: np.ndarray) -> np.ndarray:
        """The stacked row `obs` would make, without advancing (for terminal next_obs)."""
        if self.history == 1:
            return obs
        frames = np.concatenate([obs[:, None, :], self._history()[:, :-1]], axis=1)
        return frames.reshape(len(obs), -1)

    def step(self, obs: np.ndarray, reset_mask: np.ndarray | None = None) -> np.ndarray:
        if self.history == 1:
            return obs
        self._frames = np.concatenate([obs[:, None, :], self._history()[:, :-1]], axis=1)
        if reset_mask is not None and reset_mask.any():
            self._frames[reset_mask] = obs[reset_mask][:, None, :]
        return self._frames.reshape(len(obs), -1).copy()
