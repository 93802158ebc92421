"""The NavHD Double DQN update in closed form, in numpy, through public torch API only.

At batch 64 and n = 256 the arithmetic of one update is tens of microseconds; what costs is the
per-operator overhead of autograd and torch.optim (tens of operators, each several
microseconds; `Adam(fused=True).step()` alone is ~45 us here). NavHD's gradient has a short
closed form, so this module computes it, and Adam's step, with numpy on memory shared with the
torch tensors (`Tensor.numpy()`): the model, its target and the optimizer's state stay ordinary
torch objects, so checkpoints, `Policy` and the autograd path see the very same numbers.
`test_navhd_fast.py` checks it against autograd and `torch.optim.Adam`.

With x2 = 2 B s + b, S = sin(x2), h = (S - sin(b)) / 2 (equation (1)) and q = C h:
    q = (S C^T - C sin(b)) / 2,
and with g [B, k] the Huber derivative clamp(q - y, -delta, delta) / B at the taken actions and
G = g / 2:
    dL/dC = G^T S - (sum G) sin(b)^T,   D = G C,   X = D * cos(x2),
    dL/dB = X^T (2 s),   dL/db = sum(X) - cos(b) * sum(D).

Only public torch API is used, so a torch upgrade cannot break it without notice
(`test_navhd_fast.py` fails if a private name, a version counter or `.data` comes back):
- B, b, C are the model's own Parameters, untouched in identity and storage; numpy reads and
  writes them through `p.detach().numpy()` views, so every in-place write to them (the model's
  `load_state_dict`, a hot swap) is seen, with no cache to invalidate. The target model's
  weights are copied into a work array at every update (~1.5 us) for the same reason: a
  target sync or any other write to them needs no notice.
- The gradient and Adam's two moments live in flat buffers owned here, [g; g^2] and [m; v],
  so clipping and Adam are a dozen whole-array numpy operations (~15 us; torch's fused kernel
  called directly, which only private API allows, takes ~6) instead of several per tensor. The
  backward pass and the sine below paid for the difference. The optimizer's
  state entries are views of those buffers (assigned as `Optimizer.load_state_dict` assigns
  them), so `optimizer.state_dict()` saves them as they are. Anything that replaces those
  entries (a resume's `optimizer.load_state_dict`) is noticed by identity checks, and a tensor
  given new storage (`Module.to`) by `data_ptr()`; the views are then taken afresh.
- Work arrays are preallocated per batch size: a [2B, n] float32 temporary is 128 KiB, which
  glibc serves with mmap, so allocating it per operation costs a page-fault storm each time.
- x2 = 2 B s + b is one product [2 s, 1] [B^T; b], and its gradient one product the other way;
  the sine of the online and the target phases is one `torch.sin` call (~20% faster than
  numpy's at 50k floats) on numpy's memory.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

_Arrays = tuple[np.ndarray, np.ndarray, np.ndarray]


def _navhd_tensors(model: nn.Module) -> list[torch.Tensor]:
    """A NavHD model's B, b, C."""
    tensors = [getattr(model, name, None) for name in ("B", "b", "C")]
    if not all(isinstance(t, torch.Tensor) for t in tensors):
        raise TypeError(f"{type(model).__name__} has no NavHD parameters B, b, C")
    return [t for t in tensors if isinstance(t, torch.Tensor)]


class _Work:
    """Preallocated work arrays for one batch size B.

    The inputs [2 s, 1] hold the batch's observations, then a row [0, 1], then its next
    observations: that middle row's phase is b itself, so sin(b), cos(b) and C sin(b) come out
    of the batch's own sin, cos and product instead of three more calls; in the backward pass
    a row -sum(G) of G beside it turns the sin(b) and cos(b) terms of dL/dC and dL/db into one
    more row of the same products. The phases of the online net (2B + 1 rows) and of the target
    net ([0; next_obs], B + 1 rows) share one array, so one sine call covers both.
    """

    def __init__(self, batch: int, n: int, d: int, k: int) -> None:
        f32 = np.float32
        self.s = np.ones((2 * batch + 1, d + 1), f32)
        self.s[batch, :d] = 0.0
        self.W = np.empty((d + 1, n), f32)  # [B^T; b] of the online net
        self.tW = np.empty((d + 1, n), f32)  # [B^T; b] of the target net
        self.phases = np.empty((3 * batch + 2, n), f32)  # phases, then their sines
        self.phases_t = torch.from_numpy(self.phases)  # the same memory, for torch.sin
        self.S = self.phases[:2 * batch + 1]  # the online net's rows
        self.xt = self.phases[2 * batch + 1:]  # the target net's rows
        self.cos = np.empty((batch + 1, n), f32)  # cos(x2) of the batch, then cos(b)
        self.D = np.empty((batch + 1, n), f32)
        self.G = np.zeros((batch + 1, k), f32)
        self.dW = np.empty((d + 1, n), f32)  # [dL/dB^T; dL/db]
        self.minus_ones = np.full(batch, -1.0, f32)
        self.rows = np.arange(batch)
        self.next_rows = self.rows + 1


class FastNavHDUpdate:
    """One Double DQN + Huber + grad-clip + Adam step for a `NavHD` model, as numpy.

    Args:
        model, target: the online and target NavHD models (same shapes, float32 on the CPU).
        optimizer: the model's `torch.optim.Adam` over exactly B, b, C in one group, without
            weight decay, amsgrad or maximize (its state tensors are updated in place).
    """

    def __init__(self, model: nn.Module, target: nn.Module, optimizer: torch.optim.Adam) -> None:
        if not isinstance(optimizer, torch.optim.Adam):
            raise TypeError(f"the fast NavHD update implements Adam, got {type(optimizer)}")
        self.model, self.target, self.optimizer = model, target, optimizer
        self.params = _navhd_tensors(model)
        self.target_params = _navhd_tensors(target)
        groups = optimizer.param_groups
        if len(groups) != 1 or [id(p) for p in groups[0]["params"]] != [id(p) for p in
                                                                        self.params]:
            raise ValueError("the fast NavHD update needs one Adam group holding B, b, C")
        self._check_group(groups[0])
        if any(p.dtype != torch.float32 or p.device.type != "cpu"
               for p in self.params + self.target_params):
            raise ValueError("the fast NavHD update runs on float32 CPU tensors")
        self.n, self.d = self.params[0].shape
        self.k = self.params[2].shape[0]
        sizes = [p.numel() for p in self.params]
        ends = np.cumsum(sizes).tolist()
        self._spans = list(zip([0, *ends[:-1]], ends, strict=True))
        # [g; g^2]: the flat gradient (dL/dB, dL/db, dL/dC), and room for its square, so that
        # Adam's two moment updates are one product and one sum over [m; v]
        self._gg = np.zeros((2, ends[-1]), np.float32)
        self._grad = self._gg[0]
        self._grads = tuple(self._grad[lo:hi].reshape(p.shape)
                            for p, (lo, hi) in zip(self.params, self._spans, strict=True))
        # [b1; b2] and [1 - b1; 1 - b2] as whole rows: numpy's broadcasting of a [2, 1] column
        # costs more here than the multiplication itself
        self._betas = np.empty((2, ends[-1]), np.float32)
        self._coefs = np.empty((2, ends[-1]), np.float32)
        self._betas_of: tuple[float, float] | None = None
        self._work: dict[int, _Work] = {}
        self._ptrs: tuple[int, ...] | None = None
        self._target_ptrs: tuple[int, ...] | None = None
        self._bound: tuple | None = None

    @staticmethod
    def _check_group(group: dict) -> None:
        if (group["weight_decay"] or group["amsgrad"] or group["maximize"]
                or group.get("decoupled_weight_decay") or group.get("differentiable")):
            raise ValueError("the fast NavHD update implements plain Adam only")

    # ------------------------------------------------------------------ shared memory
    def _online_arrays(self) -> _Arrays:
        """Numpy views of the model's B, b, C, taken again if their storage moved."""
        B, b, C = self.params
        ptrs = (B.data_ptr(), b.data_ptr(), C.data_ptr())
        if ptrs != self._ptrs:
            vB, vb, vC = (p.detach().numpy() for p in self.params)
            self._views = (vB, vb, vC)
            self._ptrs = ptrs
        return self._views

    def _target_arrays(self) -> _Arrays:
        B, b, C = self.target_params
        ptrs = (B.data_ptr(), b.data_ptr(), C.data_ptr())
        if ptrs != self._target_ptrs:
            vB, vb, vC = (p.detach().numpy() for p in self.target_params)
            self._target_views = (vB, vb, vC)
            self._target_ptrs = ptrs
        return self._target_views

    def _is_bound(self) -> bool:
        """Whether the optimizer's state still holds the tensors `_bind` put there (an
        `optimizer.load_state_dict` replaces them)."""
        bound = self._bound
        if bound is None or self.optimizer.state is not bound[0]:
            return False
        for state, name, tensor in bound[1]:
            if state.get(name) is not tensor:
                return False
        return True

    def _bind(self) -> None:
        """Put Adam's moments into flat buffers (values kept) and its step counts in scalars
        written from numpy; the optimizer's state entries become views of them."""
        state_of = self.optimizer.state
        moments = torch.zeros(2, len(self._grad))  # [exp_avg; exp_avg_sq]
        steps = []
        for p, (lo, hi) in zip(self.params, self._spans, strict=True):
            state = state_of[p]  # empty before the first step, as in torch's Adam
            for flat, key in ((moments[0], "exp_avg"), (moments[1], "exp_avg_sq")):
                view = flat[lo:hi].view_as(p)
                if key in state:
                    view.copy_(state[key])
                state[key] = view
            steps.append(float(state.get("step", 0.0)))
            # each its own float32 scalar, as torch's Adam keeps them
            state["step"] = torch.tensor(steps[-1], dtype=torch.float32)
        if len(set(steps)) != 1:
            raise ValueError("the fast NavHD update needs one Adam step count for B, b and C")
        self._t = int(steps[0])
        self._steps = [state_of[p]["step"].numpy() for p in self.params]
        self._mv = moments.numpy()
        self._bound = (state_of, [(state_of[p], name, state_of[p][name]) for p in self.params
                                  for name in ("exp_avg", "exp_avg_sq", "step")])

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """The online model's Q-values [N, k] for acting, without torch's per-call overhead."""
        B, b, C = self._online_arrays()
        x2 = (obs * 2.0) @ B.T  # scaling [N, d] is cheaper than scaling B
        x2 += b
        np.sin(x2, out=x2)
        q = x2 @ C.T
        q -= C @ np.sin(b)
        q *= 0.5
        return q

    # ------------------------------------------------------------------ the update
    def loss_and_gradient(
        self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray,
        dones: np.ndarray, gamma: float | np.ndarray, delta: float,
        weights: np.ndarray | None = None,
    ) -> tuple[float, float]:
        """The Huber loss of equation (6) on Double DQN targets and its gradient, unclipped, in
        `gradients()`; returns (loss, mean Q of the taken actions). Changes no parameter.

        `gamma` discounts the bootstrap: one scalar, or one per sample [B] (gamma^m of n-step
        transitions, navhd.learn.nstep). `weights` [B] (prioritized replay's importance-sampling
        weights, navhd.learn.per) scale each sample's loss and so its gradient:
        L = sum_i w_i huber(q_i - y_i) / B; None is L's unweighted mean, as before.
        The TD errors q - y [B] are left in `td_errors`."""
        B, b, C = self._online_arrays()
        n_batch, d = len(actions), self.d
        w = self._work.get(n_batch)
        if w is None:
            w = self._work[n_batch] = _Work(n_batch, self.n, d, self.k)
        rows = w.rows

        # Online net on [obs; 0; next_obs] in one product: x2 = [2 s, 1] [B^T; b] ...
        mid = n_batch  # the row whose phase is b
        np.multiply(obs, 2.0, out=w.s[:mid, :d])
        np.multiply(next_obs, 2.0, out=w.s[mid + 1:, :d])
        w.W[:d] = B.T
        w.W[d] = b
        np.matmul(w.s, w.W, out=w.S)
        # ... and the target net on [0; next_obs]: the first row's phase is the target's b
        tB, tb, tC = self._target_arrays()
        w.tW[:d] = tB.T
        w.tW[d] = tb
        np.matmul(w.s[mid:], w.tW, out=w.xt)
        np.cos(w.S[:mid + 1], out=w.cos)  # for the gradient, before the sines overwrite them
        torch.sin(w.phases_t, out=w.phases_t)  # ~20% faster than numpy's sine at this size
        q_all = w.S @ C.T
        q_all -= q_all[mid]  # C sin(b)
        q_all *= 0.5
        next_actions = q_all[mid + 1:].argmax(axis=1)  # Double DQN: online net chooses ...
        q_next = w.xt @ tC.T
        next_q = q_next[w.next_rows, next_actions]  # ... the target net values it
        next_q -= q_next[0, next_actions]
        next_q *= 0.5 * gamma
        next_q *= 1.0 - dones
        y = np.add(next_q, rewards, out=next_q)  # equation (5): r + gamma (1 - done) Q'
        q = q_all[rows, actions]
        diff = q - y
        self.td_errors = diff
        clipped = np.minimum(np.maximum(diff, -delta), delta)
        if weights is not None:  # each sample's loss, and its derivative, times its weight
            diff = diff * weights
            clipped_w = clipped * weights
            # sum_i w_i clipped_i (diff_i - clipped_i / 2)
            loss_sum = float(np.dot(clipped, diff)) - 0.5 * float(np.dot(clipped_w, clipped))
            clipped = clipped_w
        else:
            # Huber: 0.5 d^2 inside delta, linear outside; = clipped (diff - clipped / 2)
            loss_sum = float(np.dot(clipped, diff)) - 0.5 * float(np.dot(clipped, clipped))

        # The Huber derivative, halved (see the module docstring), and a row -sum(G): with
        # the rows sin(b) of S and cos(b) of cos, the products below give
        # dL/dC = G^T S - sum(G) sin(b)^T and dL/db = sum(X) - cos(b) sum(D).
        G = w.G
        G.fill(0.0)
        G[rows, actions] = clipped * (0.5 / n_batch)
        np.matmul(w.minus_ones, G[:mid], out=G[mid])
        np.matmul(G, C, out=w.D)
        X = w.cos
        X *= w.D
        np.matmul(w.s[:mid + 1].T, X, out=w.dW)  # [X^T 2 s; sum(X)] transposed
        gB, gb, gC = self._grads
        gB[:] = w.dW[:d].T
        gb[:] = w.dW[d]
        np.matmul(G.T, w.S[:mid + 1], out=gC)
        return loss_sum / n_batch, float(np.add.reduce(q)) / n_batch

    def gradients(self) -> _Arrays:
        """dL/dB, dL/db, dL/dC of the last `loss_and_gradient` (views of the flat buffer, which
        `adam_step` reads and then uses as scratch space)."""
        return self._grads

    def __call__(
        self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray, next_obs: np.ndarray,
        dones: np.ndarray, gamma: float | np.ndarray, delta: float, max_grad_norm: float,
        weights: np.ndarray | None = None,
    ) -> tuple[float, float]:
        """Update the model in place; returns (Huber loss, mean Q of the taken actions)."""
        result = self.loss_and_gradient(obs, actions, rewards, next_obs, dones, gamma, delta,
                                        weights)
        grad = self._grad
        norm = math.sqrt(float(np.dot(grad, grad)))
        if norm > max_grad_norm:  # as clip_grad_norm_: scale by max / (norm + 1e-6)
            grad *= max_grad_norm / (norm + 1e-6)
        self.adam_step()
        return result

    def adam_step(self) -> None:
        """`torch.optim.Adam`'s step on the flat buffers, with the gradient in `gradients()`
        (which it consumes: the buffer is scratch space afterwards).

        Per element, as torch's fused kernel: m = b1 m + (1 - b1) g,
        v = b2 v + (1 - b2) g^2, p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps),
        with the two bias corrections folded into scalars.
        """
        if not self._is_bound():
            self._bind()
        group = self.optimizer.param_groups[0]
        self._check_group(group)
        lr, eps = float(group["lr"]), float(group["eps"])
        beta1, beta2 = group["betas"]
        self._t += 1
        for count in self._steps:  # torch's Adam adds 1 to each state step first
            count[...] = self._t
        if self._betas_of != (beta1, beta2):
            self._betas[0], self._betas[1] = beta1, beta2
            self._coefs[0], self._coefs[1] = 1.0 - beta1, 1.0 - beta2
            self._betas_of = (beta1, beta2)
        gg, mv = self._gg, self._mv
        np.multiply(gg[0], gg[0], out=gg[1])
        np.multiply(gg, self._coefs, out=gg)  # [(1 - b1) g; (1 - b2) g^2]
        np.multiply(mv, self._betas, out=mv)
        np.add(mv, gg, out=mv)  # [m; v]
        # lr/bc1 m / (sqrt(v)/sqrt(bc2) + eps) = lr/bc1 sqrt(bc2) m / (sqrt(v) + eps sqrt(bc2))
        bc2_sqrt = math.sqrt(1.0 - beta2 ** self._t)
        step = gg[1]
        np.sqrt(mv[1], out=step)
        np.add(step, eps * bc2_sqrt, out=step)
        np.divide(mv[0], step, out=step)
        np.multiply(step, lr / (1.0 - beta1 ** self._t) * bc2_sqrt, out=step)
        for p, (lo, hi) in zip(self._online_arrays(), self._spans, strict=True):
            np.subtract(p, step[lo:hi].reshape(p.shape), out=p)
