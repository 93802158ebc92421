"""Prioritized experience replay (Schaul et al. 2016, proportional variant) for DQN.

Transition i is sampled with probability P(i) = p_i^alpha / sum_j p_j^alpha, where p_i =
|TD error_i| + eps from the last update that sampled it (a new transition gets the largest p
seen so far, so it is replayed at least once soon). The bias this brings is corrected by
importance-sampling weights w_i = (N P(i))^-beta / max_j (N P(j))^-beta, the max over the whole
buffer (from the smallest priority), so every weight is <= 1; the trainer anneals beta from
`beta0` to 1. A batch is stratified: B equal slices of the total mass, one uniform draw in each.

`SumTree` keeps the p^alpha in the leaves of a binary tree in one numpy array per reduction (a
sum and a min), so that sampling a batch and updating its priorities are O(B log N), as whole
array operations level by level (17 levels at 100,000 transitions), never a Python loop over
the batch. Everything is numpy; the sampler's generator is seeded by the trainer.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from navhd.learn.replay import ReplayBuffer


class SumTree:
    """Leaves 0..capacity-1 with non-negative values; sums and minima over any prefix tree.

    `sum[1]` is the total and `min[1]` the smallest leaf among those set (unset leaves are 0 in
    the sum tree and +inf in the min tree, so they are never sampled and never the minimum).
    Node j has children 2j and 2j + 1; leaf i is node `size + i` with size a power of two.
    """

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"sum tree capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.size = 1 << max(0, (capacity - 1).bit_length())
        self.levels = self.size.bit_length() - 1  # edges from the root to a leaf
        self.sum = np.zeros(2 * self.size, np.float64)
        self.min = np.full(2 * self.size, np.inf, np.float64)

    @property
    def total(self) -> float:
        return float(self.sum[1])

    @property
    def smallest(self) -> float:
        return float(self.min[1])

    def leaves(self) -> np.ndarray:
        return self.sum[self.size:self.size + self.capacity]

    def set(self, index: np.ndarray, value: np.ndarray | float) -> None:
        """leaf[index] = value (index [n] ints in [0, capacity), repeats: the last wins), and
        every ancestor recomputed from its children (no running sums, so no drift)."""
        node = np.asarray(index, np.intp) + self.size
        value = np.broadcast_to(np.asarray(value, np.float64), node.shape)
        if len(node) and (not np.all(value >= 0.0) or not np.all(np.isfinite(value))):
            raise ValueError("priorities must be finite and >= 0")
        self.sum[node] = value
        self.min[node] = value
        for _ in range(self.levels):  # a repeated node computes the same value twice: harmless
            node = node >> 1
            left = node << 1
            self.sum[node] = self.sum[left] + self.sum[left + 1]
            self.min[node] = np.minimum(self.min[left], self.min[left + 1])

    def find(self, mass: np.ndarray) -> np.ndarray:
        """For each mass u in [0, total), the leaf i with prefix(i) <= u < prefix(i) + leaf(i)
        (prefix: the sum of the leaves before i). Leaves of value 0 are never returned."""
        u = np.array(mass, np.float64)
        node = np.ones(len(u), np.intp)
        for _ in range(self.levels):
            left = node << 1
            left_mass = self.sum[left]
            # right where u is past the left subtree, unless rounding left the right one empty
            right = (u >= left_mass) & (self.sum[left + 1] > 0.0)
            right |= left_mass <= 0.0
            u -= np.where(right, left_mass, 0.0)
            node = left + right
        return node - self.size


class PrioritizedReplayBuffer(ReplayBuffer):
    """`ReplayBuffer` whose batches are drawn by priority, with IS weights.

    Args:
        capacity, obs_dim: as ReplayBuffer.
        alpha: priority exponent (0 would be uniform; > 0 here).
        eps: added to |TD error| so that no transition's probability is 0.
        seed: seeds this buffer's sampling generator.

    `sample_prioritized(B, beta)` returns (indices, weights, obs, actions, rewards, next_obs,
    dones, steps) as numpy arrays; `update_priorities(indices, td_errors)` after the update.
    """

    def __init__(self, capacity: int, obs_dim: int, alpha: float, eps: float = 1e-3,
                 seed: int = 0) -> None:
        super().__init__(capacity, obs_dim, seed=seed)
        if not alpha > 0.0:
            raise ValueError(f"prioritized replay needs alpha > 0, got {alpha}")
        if not eps > 0.0:
            raise ValueError(f"prioritized replay needs eps > 0, got {eps}")
        self.alpha, self.eps = float(alpha), float(eps)
        self.tree = SumTree(capacity)
        self.max_priority = 1.0  # p (before ^alpha) given to new transitions
        self.rng = np.random.default_rng(seed)

    def add(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
            next_obs: np.ndarray, terminated: np.ndarray, steps: np.ndarray | int = 1) -> None:
        n = min(len(np.asarray(actions)), self.capacity)
        slots = (self.pos + np.arange(n)) % self.capacity  # where super().add writes them
        super().add(obs, actions, rewards, next_obs, terminated, steps)
        if n:
            self.tree.set(slots, self.max_priority ** self.alpha)

    def probabilities(self, index: np.ndarray) -> np.ndarray:
        return self.tree.sum[np.asarray(index, np.intp) + self.tree.size] / self.tree.total

    def sample_indices(self, batch_size: int) -> np.ndarray:
        """Stratified by mass: one uniform draw in each of B equal slices of the total."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        total = self.tree.total
        u = (np.arange(batch_size) + self.rng.random(batch_size)) * (total / batch_size)
        return self.tree.find(np.minimum(u, np.nextafter(total, 0.0)))

    def weights(self, index: np.ndarray, beta: float) -> np.ndarray:
        """w_i = (N P(i))^-beta / max_j (N P(j))^-beta = (P(i) / P_min)^-beta, float32."""
        p = self.tree.sum[np.asarray(index, np.intp) + self.tree.size]
        return (p / self.tree.smallest) ** (-beta)

    def sample_prioritized(self, batch_size: int, beta: float) -> tuple[np.ndarray, ...]:
        idx = self.sample_indices(batch_size)
        rows, d = self._rows_np[idx], self.obs_dim
        return (idx, self.weights(idx, beta).astype(np.float32), rows[:, :d],
                self._actions_np[idx], rows[:, 2 * d], rows[:, d:2 * d], rows[:, 2 * d + 1],
                rows[:, 2 * d + 2])

    def update_priorities(self, index: np.ndarray, td_errors: np.ndarray) -> None:
        p = np.abs(np.asarray(td_errors, np.float64)) + self.eps
        self.max_priority = max(self.max_priority, float(p.max()))
        self.tree.set(index, p ** self.alpha)

    def state_dict(self) -> dict[str, Any]:
        import torch  # checkpoints are read back with weights_only=True: tensors, not arrays

        state = super().state_dict()
        state["per"] = {"alpha": self.alpha, "eps": self.eps, "max_priority": self.max_priority,
                        "leaves": torch.from_numpy(self.tree.leaves()[:self.size].copy()),
                        "rng": self.rng.bit_generator.state}
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        per = state.get("per")
        n = self.size
        self.tree = SumTree(self.capacity)
        if per is None:  # a uniform replay's state: every stored transition at max priority
            self.max_priority = 1.0
            self.tree.set(np.arange(n), 1.0)
            return
        if (per["alpha"], per["eps"]) != (self.alpha, self.eps):
            raise ValueError(f"replay state has per alpha, eps = {per['alpha']}, {per['eps']}; "
                             f"the buffer {self.alpha}, {self.eps}")
        self.max_priority = float(per["max_priority"])
        self.tree.set(np.arange(n), per["leaves"].numpy())
        self.rng.bit_generator.state = per["rng"]
