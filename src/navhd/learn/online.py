"""Online Double DQN fed from outside (the learner node), with checkpoints and model versions.

`OnlineLearner` wraps a `DQNTrainer`: transitions arrive in any batch size (a topic delivers them
one at a time, a rosbag2 replay in thousands), `step()` runs the updates they pay for, and every
`publish_every` updates a new model version is due: checkpointed atomically to `out/model.pt`
(with the trainer's replay, optimizer and RNG state) and handed out as checkpoint bytes. A learner
killed at any point restarts from that file with the same version counter.

It learns 1-step targets only (`n_step` = 1): transitions from a topic or a bag do not say
which of them follow which in one episode, and an n-step return needs exactly that.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from navhd.checkpoint import checkpoint_to_bytes, load_checkpoint, save_checkpoint
from navhd.learn.data import DataError, TransitionArrays
from navhd.learn.dqn import DQNConfig, DQNTrainer
from navhd.models import build

log = logging.getLogger(__name__)


@dataclass
class OnlineConfig:
    publish_every: int = 200
    """Gradient updates between model versions."""
    learning_starts: int = 256
    """Transitions in the replay before the first update."""
    updates_per_transition: float = 1.0
    """Updates paid for by each new transition (the replay ratio)."""


class OnlineLearner:
    """Args:
    out: folder for `model.pt`; if it holds one, the learner resumes from it.
    initial: a checkpoint (path or bytes) to start from when not resuming; None = fresh.
    model_name, hyper, layout: the fresh model (ignored when a checkpoint is used).
    """

    def __init__(
        self,
        out: str | Path,
        *,
        initial: str | bytes | None = None,
        model_name: str = "navhd",
        hyper: dict | None = None,
        layout=None,
        dqn: DQNConfig | None = None,
        online: OnlineConfig | None = None,
        seed: int = 0,
    ) -> None:
        if dqn is not None and dqn.n_step != 1:
            raise ValueError(f"OnlineLearner learns 1-step targets only, got n_step={dqn.n_step}"
                             ": topic and bag transitions carry no episode order to sum "
                             "n-step returns over")
        self.out = Path(out)
        self.path = self.out / "model.pt"
        self.online = online or OnlineConfig()
        self.resumed = self.path.exists()
        source = self.path if self.resumed else initial
        if source is not None:
            ckpt = load_checkpoint(source)
            self.model_name, self.hyper, self.layout = ckpt.model_name, ckpt.hyper, ckpt.layout
            model = ckpt.build_model()
            self.version = int(ckpt.extra.get("model_version", 0))
        else:
            ckpt = None
            self.model_name, self.hyper, self.layout = model_name, dict(hyper or {}), layout
            model = build(model_name, **self.hyper)
            self.hyper = dict(model.hyper)
            self.version = 0
        self.trainer = DQNTrainer(model.train(), dqn, seed=seed)
        if self.resumed and ckpt is not None and ckpt.trainer_state is not None:
            self.trainer.load_state_dict(ckpt.trainer_state)
        self.credit = 0.0
        self.rejected = 0
        self.transitions = 0
        self._since_version = 0

    @property
    def num_sensors(self) -> int:
        return int(self.trainer.obs_dim)

    def add(self, batch: TransitionArrays) -> int:
        """Queue transitions into the replay; invalid ones are refused and counted, not raised."""
        try:
            self.trainer.observe(batch, validate=True)
        except (DataError, ValueError) as exc:
            if len(batch.actions) > 1:  # keep the good rows of a batch with a bad one
                return sum(
                    self.add(TransitionArrays(*(f[i : i + 1] for f in batch)))
                    for i in range(len(batch.actions))
                )
            self.rejected += 1
            log.warning("refused a transition: %s", exc)
            return 0
        n = len(batch.actions)
        self.transitions += n
        self.trainer.env_steps += n
        self.credit += n * self.online.updates_per_transition
        return n

    def step(self, max_updates: int = 50) -> bool:
        """Run up to `max_updates` of the updates earned so far. True when a version is due."""
        if len(self.trainer.replay) < max(
            self.online.learning_starts, self.trainer.config.batch_size
        ):
            return False
        while self.credit >= 1.0 and max_updates > 0:
            self.trainer.update()
            self.credit -= 1.0
            max_updates -= 1
            self._since_version += 1
            if self._since_version >= self.online.publish_every:
                return True
        return False

    def new_version(self) -> tuple[int, bytes]:
        """Bump the version, checkpoint it atomically, and return (version, checkpoint bytes)."""
        self.version += 1
        self._since_version = 0
        common: dict[str, Any] = dict(
            model_name=self.model_name,
            hyper=self.hyper,
            layout=self.layout,
            model=self.trainer.model,
            extra={"model_version": self.version},
        )
        save_checkpoint(
            self.path,
            optimizer=self.trainer.optimizer,
            trainer_state=self.trainer.state_dict(),
            **common,
        )
        return self.version, checkpoint_to_bytes(**common)  # what the policy needs, no replay


def transitions_from_messages(msgs, width: int) -> tuple[TransitionArrays, int]:
    """navhd_msgs/Transition messages -> (TransitionArrays, how many had the wrong width)."""
    total = len(msgs)
    msgs = [m for m in msgs if len(m.state) == width and len(m.next_state) == width]
    arrays = TransitionArrays(
        obs=np.array([np.asarray(m.state, dtype=np.float32) for m in msgs]),
        actions=np.array([m.action for m in msgs], dtype=np.int64),
        rewards=np.array([m.reward for m in msgs], dtype=np.float32),
        next_obs=np.array([np.asarray(m.next_state, dtype=np.float32) for m in msgs]),
        terminated=np.array([m.terminated for m in msgs], dtype=bool),
        truncated=np.array([m.truncated for m in msgs], dtype=bool),
    )
    if not msgs:  # keep the [0, width] shape the trainer expects
        arrays = arrays._replace(
            obs=np.zeros((0, width), np.float32), next_obs=np.zeros((0, width), np.float32)
        )
    return arrays, total - len(msgs)
