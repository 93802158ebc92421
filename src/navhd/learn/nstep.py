"""n-step returns: each env's stream of 1-step transitions turned into n-step ones.

Env e's transitions (s_t, a_t, r_t, s_{t+1}) wait in a window of up to n. A full window gives
its oldest one as

    (s_t, a_t, R = sum_{i<m} gamma^i r_{t+i}, s_{t+m}, terminated, m)

with m = n. An episode that ends inside the window gives every transition in it, each with m
cut at the end (m = the steps left). A terminated one does not bootstrap. A truncated one does,
from its last next_obs: the rule of the 1-step replay, where truncation is not a terminal. The
target is then R + gamma^m (1 - terminated) Q'(s_{t+m}, argmax_a Q(s_{t+m}, a)). The replay
stores m with each row, so 1-step rows (m = 1) and n-step rows can sit side by side.

Pure numpy, vectorised over envs. One call takes at most one transition per env: the rows of a
vector step. The pending windows are in `state_dict`, so a trainer that is saved and restored
mid-episode continues the same windows.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np


class NStepTransitions(NamedTuple):
    """Finished n-step transitions.

    Shapes:
        obs [N, d] float32; actions [N] int64; rewards [N] float32 (the discounted sum R);
        next_obs [N, d] float32 (s_{t+m}); terminated [N] bool; steps [N] int64 (m, 1..n).
    """

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    steps: np.ndarray


class NStepAccumulator:
    """Per-env windows of pending transitions.

    Args:
        num_envs: streams (envs stepped together); `push` names the stream of each row.
        obs_dim: observation width.
        n: the window, >= 1 (1 gives every transition back at once, as it came).
        gamma: the discount of the returns.
    """

    def __init__(self, num_envs: int, obs_dim: int, n: int, gamma: float) -> None:
        if n < 1:
            raise ValueError(f"n-step needs n >= 1, got {n}")
        self.num_envs, self.obs_dim, self.n, self.gamma = num_envs, obs_dim, n, gamma
        self.obs = np.zeros((num_envs, n, obs_dim), np.float32)
        self.actions = np.zeros((num_envs, n), np.int64)
        self.rewards = np.zeros((num_envs, n), np.float64)
        self.next_obs = np.zeros((num_envs, obs_dim), np.float32)  # of the newest, for flush
        self.count = np.zeros(num_envs, np.int64)  # pending per env, 0..n-1 between calls
        j = np.arange(n)
        # suffix[j, i] = gamma^(i - j) for i >= j: R_j = sum_i rewards_i suffix[j, i]
        self._suffix = np.where(j[None, :] >= j[:, None],
                                gamma ** (j[None, :] - j[:, None]).astype(np.float64), 0.0)
        self._slots = j

    def pending(self) -> int:
        return int(self.count.sum())

    def push(
        self, envs: np.ndarray, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
        next_obs: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
    ) -> NStepTransitions:
        """Add one transition to each env in `envs`; returns the n-step transitions finished.

        Shapes: envs [B] distinct ints in [0, num_envs); the rest as TransitionArrays [B].
        The output is ordered by row of the input, oldest transition first within a row.
        """
        envs = np.asarray(envs, np.intp)
        if len(np.unique(envs)) != len(envs):
            raise ValueError("one transition per env and call: envs has repeats")
        terminated = np.asarray(terminated, bool)
        ends = terminated | np.asarray(truncated, bool)
        slot = self.count[envs]
        self.obs[envs, slot] = obs
        self.actions[envs, slot] = actions
        self.rewards[envs, slot] = rewards
        self.next_obs[envs] = next_obs
        filled = slot + 1
        j = self._slots[None, :]
        # an episode's end empties its window; otherwise a full window gives its oldest
        emit = np.where(ends[:, None], j < filled[:, None],
                        (filled[:, None] == self.n) & (j == 0))
        out = self._emit(envs, emit, filled, np.asarray(next_obs, np.float32), terminated)
        full = envs[~ends & (filled == self.n)]
        if len(full):  # slide: the oldest went out
            self.obs[full, :-1] = self.obs[full, 1:]
            self.actions[full, :-1] = self.actions[full, 1:]
            self.rewards[full, :-1] = self.rewards[full, 1:]
        self.count[envs] = np.where(ends, 0, np.minimum(filled, self.n - 1))
        return out

    def flush(self) -> NStepTransitions:
        """Every pending window as if its episode were truncated now: each transition
        bootstraps from its env's last next_obs. For streams that stop without an episode's
        end (the envs are reset, a run resumes on new envs). The windows are empty after."""
        envs = np.flatnonzero(self.count)
        filled = self.count[envs]
        emit = self._slots[None, :] < filled[:, None]
        out = self._emit(envs, emit, filled, self.next_obs[envs], np.zeros(len(envs), bool))
        self.count[:] = 0
        return out

    def _emit(self, envs: np.ndarray, emit: np.ndarray, filled: np.ndarray,
              next_obs: np.ndarray, terminated: np.ndarray) -> NStepTransitions:
        """The transitions at `emit` [B, n] of the windows of `envs` [B], whose first `filled`
        [B] slots hold data, all of them bootstrapping from the row's next_obs."""
        rows, cols = np.nonzero(emit)
        inside = self._slots[None, :] < filled[:, None]
        returns = (self.rewards[envs] * inside) @ self._suffix.T  # [B, n]: R from each slot
        at = envs[rows]
        return NStepTransitions(
            self.obs[at, cols], self.actions[at, cols], returns[rows, cols].astype(np.float32),
            next_obs[rows], terminated[rows], filled[rows] - cols)

    def state_dict(self) -> dict[str, Any]:
        return {"num_envs": self.num_envs, "obs_dim": self.obs_dim, "n": self.n,
                "gamma": self.gamma, "obs": self.obs.copy(), "actions": self.actions.copy(),
                "rewards": self.rewards.copy(), "next_obs": self.next_obs.copy(),
                "count": self.count.copy()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        shape = (state["num_envs"], state["obs_dim"], state["n"])
        if shape != (self.num_envs, self.obs_dim, self.n):
            raise ValueError(f"n-step state is envs x obs_dim x n = {shape}, the accumulator "
                             f"{(self.num_envs, self.obs_dim, self.n)}")
        for name in ("obs", "actions", "rewards", "next_obs", "count"):
            getattr(self, name)[...] = state[name]
