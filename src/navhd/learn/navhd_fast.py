"""The NavHD Double DQN update in closed form, in numpy, on the parameters' own memory.

At batch 64 and n = 256 the arithmetic of one update is tens of microseconds; what costs is the
per-operator overhead of autograd and torch.optim (tens of operators, each several
microseconds). NavHD's gradient has a short closed form, so this module computes it and the
Adam step with numpy on views of the torch tensors (`Tensor.numpy()` shares memory): the model,
its target and the optimizer's state stay ordinary torch objects, so checkpoints, `Policy` and
the autograd path see the very same numbers. `test_dqn.py` checks it against autograd.

With x2 = 2 B s + b, S = sin(x2), h = (S - sin(b)) / 2 (equation (1)) and q = C h:
    q = (S C^T - C sin(b)) / 2,
and with g [B, k] the Huber derivative clamp(q - y, -delta, delta) / B at the taken actions and
G = g / 2:
    dL/dC = G^T S - (sum G) sin(b)^T,   D = G C,   X = D * cos(x2),
    dL/dB = X^T (2 s),   dL/db = sum(X) - cos(b) * sum(D).

What makes it fast, beyond the closed form:
- B, b and C (and Adam's two moment tensors) are re-pointed, once, at slices of one flat buffer
  each, so the gradient is written straight into one flat array and Adam is one call of torch's
  fused CPU kernel (`torch._fused_adam_`, what `Adam(fused=True)` runs) over 3,328 numbers.
  The torch Parameters stay the same objects (only their `.data` moves), so the optimizer,
  `state_dict()` and `Policy` are unaware.
  Anything that replaces those tensors (`optimizer.load_state_dict` on resume) is noticed by
  identity / data-pointer checks and the buffers are rebuilt from the new values.
- Work arrays are preallocated per batch size: a [2B, n] float32 temporary is 128 KiB, which
  glibc serves with mmap, so allocating it per operation costs a page-fault storm each time.
- x2 = 2 B s + b is one product [2 s, 1] [B^T; b], and its gradient one product the other way.
- The target model's [B^T; b] is cached and rebuilt when its tensors'
  version counters move (the target sync is an in-place copy_, which bumps them).
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn


class _TargetCache:
    """[B^T; b] and C^T of the target model, rebuilt when its tensors change."""

    def __init__(self, target: nn.Module) -> None:
        self.B, self.b, self.C = target.B, target.b, target.C
        self.key: tuple[int, ...] | None = None

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        B, b, C = self.B, self.b, self.C
        key = (B._version, b._version, C._version, B.data_ptr(), b.data_ptr(), C.data_ptr())
        if key != self.key:
            self.W = np.ascontiguousarray(np.vstack([B.detach().numpy().T, b.detach().numpy()]))
            self.CT = np.ascontiguousarray(C.detach().numpy().T)
            self.key = key
        return self.W, self.CT


class _Work:
    """Preallocated work arrays for one batch size B.

    The inputs [2 s, 1] hold the batch's observations, then a row [0, 1], then its next
    observations: that middle row's phase is b itself, so sin(b), cos(b) and C sin(b) come out
    of the batch's own sin, cos and product instead of three more calls.
    """

    def __init__(self, batch: int, n: int, d: int, k: int) -> None:
        f32 = np.float32
        self.s = np.ones((2 * batch + 1, d + 1), f32)
        self.s[batch, :d] = 0.0
        self.W = np.empty((d + 1, n), f32)  # [B^T; b]
        self.S = np.empty((2 * batch + 1, n), f32)  # phases x2, then their sines
        self.xt = np.empty((batch + 1, n), f32)  # target net's phases, then their sines
        self.cos = np.empty((batch + 1, n), f32)  # cos(x2) of the batch, then cos(b)
        self.D = np.empty((batch, n), f32)
        self.G = np.zeros((batch, k), f32)
        self.dW = np.empty((d + 1, n), f32)  # [dL/dB^T; sum(X)]
        self.rows = np.arange(batch)
        self.next_rows = self.rows + 1


class FastNavHDUpdate:
    """One Double DQN + Huber + grad-clip + Adam step for a `NavHD` model, as numpy.

    Args:
        model, target: the online and target NavHD models (same shapes).
        optimizer: the model's `torch.optim.Adam` (its state tensors are updated in place).
    """

    @staticmethod
    def available() -> bool:
        """Whether this torch has the one-call Adam kernel used here (torch >= 2.4 on CPU)."""
        return hasattr(torch, "_fused_adam_")

    def __init__(self, model: nn.Module, target: nn.Module, optimizer: torch.optim.Adam) -> None:
        if not self.available():
            raise RuntimeError("this torch has no torch._fused_adam_; use the autograd update")
        self.model, self.target, self.optimizer = model, target, optimizer
        self.params = [model.B, model.b, model.C]
        self.n, self.d = model.B.shape
        self.k = model.C.shape[0]
        self._target = _TargetCache(target)
        self._work: dict[int, _Work] = {}
        self._bound: tuple | None = None

    # ------------------------------------------------------------------ flat buffers
    def _binding_key(self) -> tuple:
        # optimizer.load_state_dict replaces the whole state dict (held here, so compared by
        # identity); load_state_dict on the model copies in place, so the pointers stay
        B, b, C = self.params
        return (self.optimizer.state, B.data_ptr(), b.data_ptr(), C.data_ptr())

    def _is_bound(self) -> bool:
        key = self._bound
        if key is None or self.optimizer.state is not key[0]:
            return False
        B, b, C = self.params
        return (B.data_ptr(), b.data_ptr(), C.data_ptr()) == key[1:]

    def _bind(self) -> None:
        """Point B, b, C and their Adam moments at one flat buffer each (values kept)."""
        sizes = [p.numel() for p in self.params]
        ends = np.cumsum(sizes).tolist()
        starts = [0, *ends[:-1]]
        flat = {name: torch.zeros(ends[-1]) for name in ("param", "exp_avg", "exp_avg_sq", "grad")}
        steps = []
        for p, lo, hi in zip(self.params, starts, ends, strict=True):
            state = self.optimizer.state[p]  # empty before the first step, as in torch's Adam
            for key in ("exp_avg", "exp_avg_sq"):
                view = flat[key][lo:hi].view_as(p)
                if key in state:
                    view.copy_(state[key])
                state[key] = view
            view = flat["param"][lo:hi].view_as(p)
            view.copy_(p.detach())
            p.data = view
            steps.append(float(state.get("step", 0.0)))
            state["step"] = torch.tensor(steps[-1])  # each its own scalar, as torch keeps them
        if len(set(steps)) != 1:
            raise ValueError("the fast NavHD update needs one Adam step count for B, b and C")
        self._flat = flat
        self._t = int(steps[0])
        self._step = torch.tensor(steps[0])  # the fused kernel's step count (it reads, not adds)
        self._steps = [self._step.numpy(), *(self.optimizer.state[p]["step"].numpy()
                                             for p in self.params)]
        self._grad = flat["grad"].numpy()
        self._gB, self._gb, self._gC = (self._grad[lo:hi].reshape(p.shape) for p, lo, hi
                                        in zip(self.params, starts, ends, strict=True))
        self._views = tuple(p.detach().numpy() for p in self.params)
        self._bound = self._binding_key()

    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not self._is_bound():
            self._bind()
        return self._views

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """The online model's Q-values [N, k] for acting, without torch's per-call overhead."""
        B, b, C = self._arrays()
        x2 = (obs * 2.0) @ B.T  # scaling [N, d] is cheaper than scaling B
        x2 += b
        np.sin(x2, out=x2)
        q = x2 @ C.T
        q -= C @ np.sin(b)
        q *= 0.5
        return q

    # ------------------------------------------------------------------ the update
    def __call__(
        self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray,
        dones: np.ndarray, gamma: float, delta: float, max_grad_norm: float,
    ) -> tuple[float, float]:
        """Update the model in place; returns (Huber loss, mean Q of the taken actions)."""
        B, b, C = self._arrays()
        n_batch, d = len(actions), self.d
        w = self._work.get(n_batch)
        if w is None:
            w = self._work[n_batch] = _Work(n_batch, self.n, d, self.k)
        rows = w.rows

        # Online net on [obs; 0; next_obs] in one product: x2 = [2 s, 1] [B^T; b].
        mid = n_batch  # the row whose phase is b
        np.multiply(obs, 2.0, out=w.s[:mid, :d])
        np.multiply(next_obs, 2.0, out=w.s[mid + 1:, :d])
        w.W[:d] = B.T
        w.W[d] = b
        np.matmul(w.s, w.W, out=w.S)
        np.cos(w.S[:mid + 1], out=w.cos)  # for the gradient, before the sines overwrite them
        np.sin(w.S, out=w.S)
        q_all = w.S @ C.T
        q_all -= q_all[mid]  # C sin(b)
        q_all *= 0.5
        next_actions = q_all[mid + 1:].argmax(axis=1)  # Double DQN: online net chooses ...
        tW, tCT = self._target.arrays()
        np.matmul(w.s[mid:], tW, out=w.xt)  # [0; next_obs] rows: the first is the target's b
        np.sin(w.xt, out=w.xt)
        q_next = w.xt @ tCT
        next_q = q_next[w.next_rows, next_actions]  # ... the target net values it
        next_q -= q_next[0, next_actions]
        next_q *= 0.5
        y = rewards + gamma * (1.0 - dones) * next_q  # equation (5)
        q = q_all[rows, actions]
        diff = q - y
        clipped = np.minimum(np.maximum(diff, -delta), delta)
        # Huber: 0.5 d^2 inside delta, linear outside; = clipped (diff - clipped / 2) either way
        loss_sum = float(np.dot(clipped, diff)) - 0.5 * float(np.dot(clipped, clipped))

        G = w.G  # the Huber derivative, halved (see the module docstring)
        G.fill(0.0)
        G[rows, actions] = clipped * (0.5 / n_batch)
        g_sum = np.add.reduce(G, axis=0)
        np.matmul(G, C, out=w.D)
        X = w.cos[:mid]
        X *= w.D
        np.matmul(w.s[:mid].T, X, out=w.dW)  # [X^T 2 s; sum(X)] transposed
        self._gB[:] = w.dW[:d].T
        np.subtract(w.dW[d], w.cos[mid] * (g_sum @ C), out=self._gb)
        np.matmul(G.T, w.S[:mid], out=self._gC)
        self._gC -= g_sum[:, None] * w.S[mid]

        norm = math.sqrt(float(np.dot(self._grad, self._grad)))
        if norm > max_grad_norm:  # as clip_grad_norm_: scale by max / (norm + 1e-6)
            self._grad *= max_grad_norm / (norm + 1e-6)
        self._adam()
        return loss_sum / n_batch, float(np.add.reduce(q)) / n_batch

    def _adam(self) -> None:
        """torch.optim.Adam(fused=True)'s step, in one kernel call over the flat buffers."""
        group = self.optimizer.param_groups[0]
        if group["weight_decay"] or group["amsgrad"] or group["maximize"]:
            raise ValueError("the fast NavHD update implements plain Adam only")
        beta1, beta2 = group["betas"]
        self._t += 1
        for step in self._steps:  # torch's Adam adds 1 to each state step before the kernel
            step[...] = self._t
        flat = self._flat
        torch._fused_adam_(
            [flat["param"]], [flat["grad"]], [flat["exp_avg"]], [flat["exp_avg_sq"]], [],
            [self._step], lr=group["lr"], beta1=beta1, beta2=beta2, weight_decay=0.0,
            eps=group["eps"], amsgrad=False, maximize=False)
