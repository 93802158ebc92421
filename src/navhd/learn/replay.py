"""A preallocated experience-replay ring buffer returning named batches (like SB3's)."""
from __future__ import annotations

import hashlib
import warnings
from typing import Any, NamedTuple

import numpy as np
import torch


class ReplayBatch(NamedTuple):
    """A sampled batch.

    Shapes:
        obs [B, d] float32; actions [B] int64; rewards [B] float32; next_obs [B, d] float32;
        dones [B] float32 (1.0 where terminated: no bootstrap; time-limit truncation is 0.0);
        steps [B] float32: m, the env steps whose rewards `rewards` sums (1 for a 1-step
        transition, up to n for an n-step one, navhd.learn.nstep); the bootstrap is gamma^m.
    """

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    next_obs: torch.Tensor
    dones: torch.Tensor
    steps: torch.Tensor


class UniformIndexSampler:
    """Uniform indices in [0, size) for replay batches, from blocks of pre-drawn floats.

    One generator call per ~64 batches instead of one per batch: inside a training loop a
    generator call is a cold path costing ~15 us, while floor(u * size) on a slice of the block
    is two small array operations. The stream is a pure function of the seed and of the sizes
    asked for; `state_dict` records where in which block it stands, so a resumed run draws the
    very indices the interrupted one would have.
    """

    BLOCK = 4096

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self._start_state = self.rng.bit_generator.state  # before the current block was drawn
        self._block = np.empty(0)
        self._next = 0

    def indices(self, size: int, n: int) -> np.ndarray:
        if self._next + n > len(self._block):
            self._start_state = self.rng.bit_generator.state
            self._block = self.rng.random(max(self.BLOCK, n))
            self._next = 0
        u = self._block[self._next:self._next + n]
        self._next += n
        return (u * size).astype(np.intp)  # floor: u < 1, so every index < size

    def state_dict(self) -> dict[str, Any]:
        return {"state": self._start_state, "block": len(self._block), "next": self._next}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["state"]
        self._start_state = state["state"]
        self._block = self.rng.random(state["block"]) if state["block"] else np.empty(0)
        self._next = state["next"]


class ReplayBuffer:
    """Fixed-capacity ring buffer of transitions; the oldest are overwritten when full.

    Args:
        capacity: number of transitions held.
        obs_dim: observation width.
        seed: seeds the sampler (its own generator, so sampling does not disturb other RNGs).
    """

    def __init__(self, capacity: int, obs_dim: int, seed: int = 0) -> None:
        if capacity < 1:
            raise ValueError(f"replay capacity must be >= 1, got {capacity}")
        self.capacity, self.obs_dim = capacity, obs_dim
        # one row per transition, [obs | next_obs | reward | done | steps], so a sample is one
        # gather
        self._rows = torch.zeros(capacity, 2 * obs_dim + 3)
        d = obs_dim
        self.obs, self.next_obs = self._rows[:, :d], self._rows[:, d:2 * d]
        self.rewards, self.dones = self._rows[:, 2 * d], self._rows[:, 2 * d + 1]
        self.steps = self._rows[:, 2 * d + 2]
        self.actions = torch.zeros(capacity, dtype=torch.int64)
        self._rows_np, self._actions_np = self._rows.numpy(), self.actions.numpy()  # shared
        self.pos = 0  # next slot to write
        self.size = 0
        self.sampler = UniformIndexSampler(seed)

    def __len__(self) -> int:
        return self.size

    def add(
        self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray,
        terminated: np.ndarray, steps: np.ndarray | int = 1,
    ) -> None:
        """Append a batch of B transitions (B may exceed what is left before the end: it wraps).

        Shapes: obs [B, d], actions [B], rewards [B], next_obs [B, d], terminated [B],
        steps [B] or one for all (numpy arrays or anything np.asarray takes).
        """
        obs, next_obs = np.asarray(obs), np.asarray(next_obs)
        actions, rewards, terminated = (np.asarray(x) for x in (actions, rewards, terminated))
        n = len(actions)
        if n == 0:
            return
        steps = np.broadcast_to(np.asarray(steps), (n,))
        if n > self.capacity:  # only the newest `capacity` survive anyway
            obs, actions, rewards, next_obs, terminated, steps = (
                x[-self.capacity:] for x in (obs, actions, rewards, next_obs, terminated, steps))
            n = self.capacity
        d, rows, acts = self.obs_dim, self._rows_np, self._actions_np
        first = min(n, self.capacity - self.pos)  # the part before the end, then the wrap
        for dst, src in ((slice(self.pos, self.pos + first), slice(0, first)),
                         (slice(0, n - first), slice(first, n))):
            if src.start == src.stop:
                continue
            rows[dst, :d] = obs[src]
            rows[dst, d:2 * d] = next_obs[src]
            rows[dst, 2 * d] = rewards[src]
            rows[dst, 2 * d + 1] = terminated[src]
            rows[dst, 2 * d + 2] = steps[src]
            acts[dst] = actions[src]
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int) -> ReplayBatch:
        """Uniform sample with replacement."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = torch.from_numpy(self.sampler.indices(self.size, batch_size))
        rows, d = self._rows[idx], self.obs_dim
        return ReplayBatch(rows[:, :d], self.actions[idx], rows[:, 2 * d], rows[:, d:2 * d],
                           rows[:, 2 * d + 1], rows[:, 2 * d + 2])

    def sample_numpy(self, batch_size: int) -> tuple[np.ndarray, ...]:
        """`sample` as numpy arrays (obs, actions, rewards, next_obs, dones, steps), same RNG
        stream."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = self.sampler.indices(self.size, batch_size)
        rows, d = self._rows_np[idx], self.obs_dim
        return (rows[:, :d], self._actions_np[idx], rows[:, 2 * d], rows[:, d:2 * d],
                rows[:, 2 * d + 1], rows[:, 2 * d + 2])

    def state_dict(self) -> dict[str, Any]:
        n = self.size
        return {
            "capacity": self.capacity, "obs_dim": self.obs_dim, "pos": self.pos, "size": n,
            "obs": self.obs[:n].clone(), "next_obs": self.next_obs[:n].clone(),
            "actions": self.actions[:n].clone(), "rewards": self.rewards[:n].clone(),
            "dones": self.dones[:n].clone(), "steps": self.steps[:n].clone(),
            "sampler": self.sampler.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if (state["capacity"], state["obs_dim"]) != (self.capacity, self.obs_dim):
            raise ValueError(
                f"replay state is capacity {state['capacity']} x {state['obs_dim']}, "
                f"buffer is {self.capacity} x {self.obs_dim}"
            )
        n = state["size"]
        for name in ("obs", "next_obs", "actions", "rewards", "dones"):
            getattr(self, name)[:n] = state[name]
        self.steps[:n] = state.get("steps", 1.0)  # written before n-step returns: all 1-step
        self.pos, self.size = state["pos"], n
        if "sampler" in state:
            self.sampler.load_state_dict(state["sampler"])
        else:  # written before the block sampler: its torch generator stream cannot continue
            seed = int.from_bytes(hashlib.sha256(state["generator"].numpy().tobytes())
                                  .digest()[:8], "little")
            self.sampler = UniformIndexSampler(seed)
            warnings.warn("replay state from an older version (torch generator): batches are "
                          "sampled from a new stream seeded by it", stacklevel=2)
