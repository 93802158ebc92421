"""Double DQN (paper section III-B, equations (5) and (6)) for any registry model.

`DQNTrainer` is usable step by step from outside (the ROS learner node feeds it Transitions):
`observe()` appends to the replay buffer, `update()` does one optimization step,
`state_dict()`/`load_state_dict()` save and restore everything. `train_loop()` drives it from a
gymnasium vector env. ReactHD, whose memory is not learned by gradients, sits behind the same
interface: `update()` calls its closed-form `q_update` with the same Double DQN targets.

With `n_step` > 1 the targets are n-step returns (navhd.learn.nstep). Only `train_loop`, or a
caller that names each row's env, can feed those: recorded transitions (a bag, a topic) are
refused, since nothing says which of them continue which.

With `per_alpha` > 0 the replay is prioritized (navhd.learn.per): batches are drawn by
|TD error|^alpha, each sample's loss is scaled by its importance-sampling weight (beta annealed
to 1), and the sampled rows' priorities are set from the update's TD errors. With
`progress_reward` > 0, `train_loop` adds that much per metre travelled to every stored reward
(the episodes' reported rewards stay the env's own).
"""
from __future__ import annotations

import contextlib
import copy
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from navhd.learn.data import TransitionArrays
from navhd.learn.envs import EpisodeStats, VectorStepper
from navhd.learn.nstep import NStepAccumulator, NStepTransitions
from navhd.learn.per import PrioritizedReplayBuffer
from navhd.learn.replay import ReplayBuffer
from navhd.models import Model
from navhd.models.reacthd import ReactHD


@dataclass
class DQNConfig:
    """Double DQN hyperparameters; defaults are the paper's Table III where it gives one."""

    gamma: float = 0.99
    """Discount factor (Table III)."""
    lr: float = 1e-3
    """Adam learning rate (Table III)."""
    batch_size: int = 64
    """Transitions per gradient update (Table III)."""
    target_update_interval: int = 50
    """Copy the online model into the target model every this many updates (Table III)."""
    eps_start: float = 1.0
    """Exploration rate at episode 0 (Table III)."""
    eps_decay: float = 0.999
    """Exploration rate is multiplied by this after every finished episode (Table III)."""
    eps_min: float = 0.1
    """Floor of the exploration rate (Table III)."""
    buffer_size: int = 100_000
    """Replay capacity in transitions (not in the paper)."""
    learning_starts: int = 1000
    """Transitions in the replay (collected or pre-filled) before the first update."""
    train_freq: int = 1
    """Vector steps between updates (each vector step is num_envs env steps)."""
    gradient_steps: int = 1
    """Updates each time training is due."""
    max_grad_norm: float = 10.0
    """Gradient norm clip (SB3's default; the paper gives none)."""
    huber_delta: float = 1.0
    """Huber loss threshold (equation (6))."""
    num_envs: int = 8
    """Environments stepped together for throughput."""
    fast_navhd: bool = True
    """NavHD only: do the update in closed form with numpy (`navhd_fast`; the same numbers as
    autograd, a fraction of its per-operator overhead)."""
    n_step: int = 1
    """Steps per return: y = sum_{i<m} gamma^i r_{t+i} + gamma^m (1 - done) Q'(s_{t+m}, .),
    m = n_step or fewer where the episode ends first (navhd.learn.nstep). 1 is the paper's
    target (equation (5))."""
    per_alpha: float = 0.0
    """Prioritized replay's exponent: P(i) ~ (|TD error_i| + per_eps)^per_alpha
    (navhd.learn.per). 0 is the paper's uniform replay."""
    per_beta0: float = 0.4
    """Prioritized replay: the importance-sampling exponent at episode 0, raised linearly to 1
    by episode `per_beta_episodes`."""
    per_beta_episodes: int = 3000
    """Prioritized replay: the episode at which beta reaches 1 (0: beta is 1 from the start)."""
    per_eps: float = 1e-3
    """Prioritized replay: added to |TD error|, so that no transition's priority is 0."""
    progress_reward: float = 0.0
    """Reward added per metre travelled to each transition `train_loop` stores (the robot's
    path in that step, from the env's info["distance"]). 0 is the paper's reward. Episode
    rewards in the logs and every evaluation stay the env's own."""

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> DQNConfig:
        known = {f.name: f.type for f in fields(cls)}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise KeyError(f"unknown DQN settings {unknown}; known: {sorted(known)}")
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def epsilon_at(config: DQNConfig, episodes: int) -> float:
    """epsilon = max(eps_min, eps_start * eps_decay ** episodes)."""
    return max(config.eps_min, config.eps_start * config.eps_decay ** episodes)


@contextlib.contextmanager
def eval_mode(model: nn.Module) -> Iterator[None]:
    """Temporarily switch batch norm / dropout to inference behaviour."""
    was_training = model.training
    model.eval()
    try:
        yield
    finally:
        model.train(was_training)


def double_dqn_targets(
    online: nn.Module, target: nn.Module, rewards: torch.Tensor, next_obs: torch.Tensor,
    dones: torch.Tensor, gamma: float | torch.Tensor,
) -> torch.Tensor:
    """Equation (5) with Double DQN's action choice:
        y = r + gamma (1 - done) Q'(s', argmax_a Q(s', a)).
    The online model picks the next action, the target model values it; a terminal transition
    (done = 1) does not bootstrap. For n-step transitions r is the discounted sum of m rewards,
    s' the state m steps on, and gamma, per sample, gamma^m.

    Shapes: rewards [B], next_obs [B, d], dones [B], gamma a scalar or [B] -> y [B].
    """
    with torch.no_grad(), eval_mode(online):
        next_actions = online(next_obs).argmax(dim=1, keepdim=True)
        next_q = target(next_obs).gather(1, next_actions).squeeze(1)
        return rewards + gamma * (1.0 - dones) * next_q


class DQNTrainer:
    """Double DQN around one model.

    Args:
        model: a registry model (`navhd.models.build`).
        config: hyperparameters.
        seed: seeds exploration and replay sampling (the model's init is seeded by its caller).
    """

    def __init__(self, model: Model, config: DQNConfig | None = None, seed: int = 0) -> None:
        if not getattr(model, "supports_rl", True):
            raise ValueError(f"model {getattr(model, 'name', type(model).__name__)!r} has no "
                             "Q-learning rule; it is an imitation baseline")
        self.model = model
        self.config = config or DQNConfig()
        cfg = self.config
        if cfg.n_step < 1:
            raise ValueError(f"n_step must be >= 1, got {cfg.n_step}")
        if cfg.per_alpha < 0 or not 0.0 <= cfg.per_beta0 <= 1.0 or cfg.per_beta_episodes < 0:
            raise ValueError("prioritized replay needs per_alpha >= 0, 0 <= per_beta0 <= 1 and "
                             f"per_beta_episodes >= 0, got {cfg.per_alpha}, {cfg.per_beta0}, "
                             f"{cfg.per_beta_episodes}")
        if cfg.per_alpha > 0 and getattr(model, "gradient_free", False):
            raise ValueError("prioritized replay weights each sample's loss gradient; "
                             f"{getattr(model, 'name', type(model).__name__)!r} learns without "
                             "gradients")
        self.k: int = model.k
        self.obs_dim: int = model.input_dim
        self.target = copy.deepcopy(model).eval()
        for p in self.target.parameters():
            p.requires_grad_(False)
        self.gradient_free = bool(getattr(model, "gradient_free", False))
        self.optimizer = (None if self.gradient_free
                          else torch.optim.Adam(model.parameters(), lr=self.config.lr, fused=True))
        self.replay: ReplayBuffer = (
            PrioritizedReplayBuffer(cfg.buffer_size, self.obs_dim, cfg.per_alpha, cfg.per_eps,
                                    seed=seed + 1) if cfg.per_alpha > 0
            else ReplayBuffer(cfg.buffer_size, self.obs_dim, seed=seed + 1))
        self.rng = np.random.default_rng(seed)
        self._has_modes = any(isinstance(m, (nn.BatchNorm1d, nn.Dropout)) for m in model.modules())
        from navhd.learn.navhd_fast import FastNavHDUpdate
        from navhd.models.navhd import NavHD

        self._fast = None
        if (self.config.fast_navhd and type(model) is NavHD and not model.shaped
                and self.optimizer is not None):
            self._fast = FastNavHDUpdate(model, self.target, self.optimizer)
        self.nstep: NStepAccumulator | None = None  # per env stream, from new_streams()
        self.episodes = 0
        self.env_steps = 0
        self.updates = 0

    @property
    def epsilon(self) -> float:
        return epsilon_at(self.config, self.episodes)

    @property
    def per_beta(self) -> float:
        """Prioritized replay's IS exponent now: per_beta0 raised linearly to 1 over
        per_beta_episodes episodes."""
        cfg = self.config
        if cfg.per_beta_episodes == 0:
            return 1.0
        return cfg.per_beta0 + (1.0 - cfg.per_beta0) * min(1.0, self.episodes
                                                            / cfg.per_beta_episodes)

    def act(self, obs: np.ndarray, epsilon: float | None = None) -> np.ndarray:
        """Epsilon-greedy actions. Shapes: obs [E, d] -> actions [E] int64."""
        eps = self.epsilon if epsilon is None else epsilon
        n = len(obs)
        if eps > 0.0:  # greedy calls (evaluation) leave the exploration RNG stream untouched
            u = self.rng.random((2, n))  # one generator call: whether to explore, and where
            explore = u[0] < eps
            random_actions = (u[1] * self.k).astype(np.int64)
            if explore.all():
                return random_actions
        if self._fast is not None:
            greedy = self._fast.q_values(obs).argmax(axis=1)
        else:
            with torch.inference_mode():
                if self._has_modes:
                    with eval_mode(self.model):
                        q = self.model(torch.from_numpy(obs))
                else:
                    q = self.model(torch.from_numpy(obs))
            greedy = q.argmax(dim=1).numpy()
        return np.where(explore, random_actions, greedy) if eps > 0.0 else greedy

    def new_streams(self, num_envs: int) -> None:
        """The envs (re)start, `num_envs` of them (`train_loop` calls it). With n_step > 1, the
        windows still pending go into the replay as truncated (they bootstrap from their last
        next_obs: their episodes are cut off here) and new, empty ones begin."""
        if self.config.n_step == 1:
            return
        if self.nstep is not None:
            self._store(self.nstep.flush())
        self.nstep = NStepAccumulator(num_envs, self.obs_dim, self.config.n_step,
                                      self.config.gamma)

    def observe(self, batch: TransitionArrays | Any, validate: bool = True,
                envs: np.ndarray | None = None) -> None:
        """Append transitions to the replay buffer (with n_step > 1, through the n-step windows).

        Args:
            batch: a TransitionArrays (or anything with its six fields, any batch size).
            validate: check shapes, ranges and NaN/Inf first (the live-env loop skips it).
            envs: n_step > 1 only: the env each row continues [B], distinct, in
                [0, num_envs of `new_streams`): one vector step's rows.
        """
        if not isinstance(batch, TransitionArrays):
            batch = TransitionArrays(*(getattr(batch, f) for f in TransitionArrays._fields))
        if validate:
            batch = batch.validated(self.obs_dim)
            if len(batch.actions) and int(batch.actions.max()) >= self.k:
                raise ValueError(f"action {int(batch.actions.max())} out of range (k={self.k})")
        if self.config.n_step == 1:
            self.replay.add(batch.obs, batch.actions, batch.rewards, batch.next_obs,
                            batch.terminated)
            return
        if envs is None or self.nstep is None:
            raise ValueError(
                f"n_step={self.config.n_step} sums each env's rewards in order: observe() needs "
                "envs= (the env of each row) after new_streams(). Recorded transitions (a bag, "
                "a topic) do not say which ones follow which: learn from them with n_step=1")
        self._store(self.nstep.push(envs, *batch))

    def _store(self, finished: NStepTransitions) -> None:
        self.replay.add(finished.obs, finished.actions, finished.rewards, finished.next_obs,
                        finished.terminated, finished.steps)

    def update(self) -> dict[str, float] | None:
        """One update on a replay batch; None while the buffer holds less than one batch."""
        cfg = self.config
        if len(self.replay) < cfg.batch_size:
            return None
        if isinstance(self.replay, PrioritizedReplayBuffer):
            return self._update_prioritized(self.replay)
        if self._fast is not None:
            obs, actions, rewards, next_obs, dones, steps = self.replay.sample_numpy(
                cfg.batch_size)
            # gamma^m per row; a 1-step row's is float32(gamma), what the scalar would give
            loss, q_mean = self._fast(obs, actions, rewards, next_obs, dones, cfg.gamma ** steps,
                                      cfg.huber_delta, cfg.max_grad_norm)
            return self._after_update(loss, q_mean)
        batch = self.replay.sample(cfg.batch_size)
        targets = double_dqn_targets(self.model, self.target, batch.rewards, batch.next_obs,
                                     batch.dones, cfg.gamma ** batch.steps)
        model = self.model
        if isinstance(model, ReactHD):  # gradient-free: a closed-form update of its memory
            loss = model.q_update(batch.obs, batch.actions, targets)
            q_mean = float(targets.mean())
        else:
            assert self.optimizer is not None, "every other RL model trains by gradient"
            q = self.model(batch.obs).gather(1, batch.actions.unsqueeze(1)).squeeze(1)
            loss_t = F.huber_loss(q, targets, delta=cfg.huber_delta)  # equation (6)
            self._gradient_step(loss_t)
            loss, q_mean = float(loss_t.detach()), float(q.detach().mean())
        return self._after_update(loss, q_mean)

    def _update_prioritized(self, replay: PrioritizedReplayBuffer) -> dict[str, float]:
        """`update` on a prioritized batch: the loss weighted by IS weights, then the batch's
        priorities set from its TD errors."""
        cfg = self.config
        idx, weights, obs, actions, rewards, next_obs, dones, steps = (
            replay.sample_prioritized(cfg.batch_size, self.per_beta))
        if self._fast is not None:
            loss, q_mean = self._fast(obs, actions, rewards, next_obs, dones, cfg.gamma ** steps,
                                      cfg.huber_delta, cfg.max_grad_norm, weights)
            replay.update_priorities(idx, self._fast.td_errors)
            return self._after_update(loss, q_mean)
        assert self.optimizer is not None, "refused in __init__ for gradient-free models"
        t = torch.from_numpy
        targets = double_dqn_targets(self.model, self.target, t(rewards), t(next_obs), t(dones),
                                     t(cfg.gamma ** steps))
        q = self.model(t(obs)).gather(1, t(actions).unsqueeze(1)).squeeze(1)
        losses = F.huber_loss(q, targets, delta=cfg.huber_delta, reduction="none")
        loss_t = (losses * t(weights)).mean()
        self._gradient_step(loss_t)
        replay.update_priorities(idx, (q - targets).detach().numpy())
        return self._after_update(float(loss_t.detach()), float(q.detach().mean()))

    def _gradient_step(self, loss_t: torch.Tensor) -> None:
        """Backward, clip the gradient norm, one optimizer step."""
        assert self.optimizer is not None
        self.optimizer.zero_grad(set_to_none=True)
        loss_t.backward()
        nn.utils.clip_grad_norm_(self.model.parameters(), self.config.max_grad_norm,
                                 foreach=True)
        self.optimizer.step()

    def _after_update(self, loss: float, q_mean: float) -> dict[str, float]:
        self.updates += 1
        if self.updates % self.config.target_update_interval == 0:
            self.target.load_state_dict(self.model.state_dict())
        return {"loss": loss, "q_mean": q_mean}

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly: target, optimizer, replay, pending n-step
        windows, counters, RNGs. (The online model's parameters go into the checkpoint's
        state_dict.)"""
        return {
            "config": self.config.to_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict() if self.optimizer else None,
            "replay": self.replay.state_dict(),
            # as tensors: checkpoints are read back with torch.load(weights_only=True)
            "nstep": None if self.nstep is None else {
                k: torch.from_numpy(v) if isinstance(v, np.ndarray) else v
                for k, v in self.nstep.state_dict().items()},
            "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "episodes": self.episodes, "env_steps": self.env_steps, "updates": self.updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.target.load_state_dict(state["target"])
        if self.optimizer is not None and state["optimizer"] is not None:
            self.optimizer.load_state_dict(state["optimizer"])
        self.replay.load_state_dict(state["replay"])
        self.nstep = None
        windows = state.get("nstep")  # absent before n-step returns: nothing pending
        if windows is not None:
            if windows["n"] != self.config.n_step:
                raise ValueError(f"the state's n-step windows are n={windows['n']}, the "
                                 f"trainer's n_step is {self.config.n_step}")
            self.nstep = NStepAccumulator(windows["num_envs"], self.obs_dim, windows["n"],
                                          windows["gamma"])
            self.nstep.load_state_dict(
                {k: v.numpy() if isinstance(v, torch.Tensor) else v for k, v in windows.items()})
        self.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        self.episodes, self.env_steps, self.updates = (
            state["episodes"], state["env_steps"], state["updates"])


def train_loop(
    trainer: DQNTrainer,
    env: Any,
    *,
    episodes: int,
    seed: int,
    eval_every: int | None = None,
    on_eval: Callable[[], None] | None = None,
    on_episode: Callable[[EpisodeStats], None] | None = None,
    time_budget_s: float = math.inf,
    max_env_steps: int | None = None,
) -> None:
    """Collect experience in a vector env and update until `trainer.episodes >= episodes`.

    Args:
        env: a gymnasium vector env (its num_envs may differ from config.num_envs).
        seed: seeds the env reset.
        eval_every: call `on_eval()` each time this many more episodes have finished.
        on_episode: called with every finished training episode's stats.
        time_budget_s: stop early after this much wall time.
        max_env_steps: stop once trainer.env_steps reaches this (for benchmarks).
    """
    cfg = trainer.config
    stepper = VectorStepper(env, seed=seed, history=getattr(trainer.model, "history", 1),
                            track_progress=cfg.progress_reward != 0.0)
    trainer.new_streams(stepper.num_envs)
    all_envs = np.arange(stepper.num_envs)
    next_eval = (trainer.episodes // eval_every + 1) * eval_every if eval_every else None
    vector_steps = 0
    t_end = time.perf_counter() + time_budget_s
    step_limit = math.inf if max_env_steps is None else max_env_steps
    while (trainer.episodes < episodes and trainer.env_steps < step_limit
           and time.perf_counter() < t_end):
        result = stepper.step(trainer.act(stepper.obs))
        envs = all_envs if result.valid.all() else np.flatnonzero(result.valid)
        transitions = result.transitions
        if result.progress is not None:  # progress_reward: the stored rewards only
            shaped = transitions.rewards + np.float32(cfg.progress_reward) * result.progress
            transitions = transitions._replace(rewards=shaped.astype(np.float32))
        trainer.observe(transitions, validate=False, envs=envs)
        trainer.env_steps += len(result.transitions.actions)  # the valid rows
        vector_steps += 1
        for stats in result.finished:
            trainer.episodes += 1
            if on_episode is not None:
                on_episode(stats)
        if len(trainer.replay) >= cfg.learning_starts and vector_steps % cfg.train_freq == 0:
            for _ in range(cfg.gradient_steps):
                trainer.update()
        if (next_eval is not None and eval_every and trainer.episodes >= next_eval
                and on_eval is not None):
            on_eval()
            next_eval = (trainer.episodes // eval_every + 1) * eval_every
