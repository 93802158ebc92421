"""Imitation learning: cross-entropy on (observation, action) pairs with early stopping."""
from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from navhd.learn.data import ImitationData
from navhd.models import Model, OnlineHDBaseline, ReactHD


@dataclass
class ImitationConfig:
    """Supervised training settings."""

    lr: float = 1e-3
    """Adam learning rate (Table III)."""
    batch_size: int = 64
    """Pairs per update (Table III)."""
    test_frac: float = 0.2
    """Held-out test share: the paper's 8:2 split."""
    val_frac: float = 0.1
    """Share of the training part held out for early stopping (the test part is never seen)."""
    split_blocks: int = 0
    """0: test and validation pairs drawn at random (seeded); B > 0: the recording cut into B
    contiguous blocks in time order and whole blocks held out (`ImitationData.split_blocks`:
    the honest test for a time series, used by the Fig. 5a experiment)."""
    patience: int = 10
    """Stop after this many epochs without a lower validation loss."""
    max_epochs: int = 200
    """Upper bound on epochs."""

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> ImitationConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise KeyError(f"unknown imitation settings {unknown}; known: {sorted(known)}")
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def confusion_matrix(pred: np.ndarray, labels: np.ndarray, k: int) -> np.ndarray:
    """[k, k] counts; row = true action, column = predicted."""
    return np.bincount(labels * k + pred, minlength=k * k).reshape(k, k)


class ImitationTrainer:
    """Trains a registry model on demonstrations.

    Args:
        model: a registry model; ReactHD (gradient_free) uses its `class_update` instead of Adam.
        config: settings.
        seed: seeds the split and the minibatch order.
    """

    def __init__(self, model: Model, config: ImitationConfig | None = None,
                 seed: int = 0) -> None:
        self.model = model
        self.config = config or ImitationConfig()
        self.seed = seed
        self.gradient_free = bool(getattr(model, "gradient_free", False))
        self.optimizer = (None if self.gradient_free
                          else torch.optim.Adam(model.parameters(), lr=self.config.lr))
        self.generator = torch.Generator().manual_seed(seed)

    @torch.no_grad()
    def predict(self, obs: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        self.model.eval()
        logits = self.model(torch.as_tensor(obs))
        self.model.train()
        return logits.argmax(1).numpy(), float("nan"), logits.numpy()

    @torch.no_grad()
    def loss_and_accuracy(self, data: ImitationData) -> tuple[float, float]:
        self.model.eval()
        logits = self.model(torch.as_tensor(data.obs))
        self.model.train()
        labels = torch.as_tensor(data.actions)
        loss = float(F.cross_entropy(logits, labels))
        return loss, float((logits.argmax(1) == labels).float().mean())

    def _epoch(self, data: ImitationData) -> float:
        obs, labels = torch.as_tensor(data.obs), torch.as_tensor(data.actions)
        order = torch.randperm(len(labels), generator=self.generator)
        bs, total = self.config.batch_size, 0.0
        for start in range(0, len(order), bs):
            idx = order[start:start + bs]
            if len(idx) < 2 and any(isinstance(m, nn.BatchNorm1d) for m in self.model.modules()):
                continue  # batch norm cannot train on one sample
            model = self.model
            if isinstance(model, ReactHD | OnlineHDBaseline):  # closed-form memory update
                total += model.class_update(obs[idx], labels[idx]) * len(idx)
                continue
            assert self.optimizer is not None, "every other model trains by gradient"
            loss = F.cross_entropy(self.model(obs[idx]), labels[idx])
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            total += float(loss.detach()) * len(idx)
        return total / max(len(order), 1)

    def fit(
        self, data: ImitationData, on_epoch: Callable[[dict[str, float]], None] | None = None
    ) -> dict[str, Any]:
        """Split, train until the validation loss stops improving, keep the best epoch.

        Returns train/val/test accuracy and the test confusion matrix (rows: true action).
        """
        k = self.model.k
        data.check_actions(k)
        cfg = self.config
        if cfg.split_blocks:
            train, test = data.split_blocks(cfg.test_frac, cfg.split_blocks, self.seed)
            fit_part, val = train.split_blocks(cfg.val_frac, cfg.split_blocks, self.seed + 1)
        else:
            train, test = data.split(cfg.test_frac, self.seed)
            fit_part, val = train.split(cfg.val_frac, self.seed + 1)
        if len(fit_part) == 0 or len(val) == 0 or len(test) == 0:
            raise ValueError(f"{len(data)} pairs are too few to split train/val/test")
        self.model.train()
        best_loss, best_state, best_epoch, stale = float("inf"), None, 0, 0
        for epoch in range(1, cfg.max_epochs + 1):
            train_loss = self._epoch(fit_part)
            val_loss, val_acc = self.loss_and_accuracy(val)
            if on_epoch is not None:
                on_epoch({"epoch": epoch, "train_loss": train_loss, "val_loss": val_loss,
                          "val_acc": val_acc})
            if val_loss < best_loss - 1e-6:
                best_loss, best_epoch, stale = val_loss, epoch, 0
                best_state = copy.deepcopy(self.model.state_dict())
            else:
                stale += 1
                if stale >= cfg.patience:
                    break
        if best_state is not None:  # max_epochs >= 1, so the first epoch set it
            self.model.load_state_dict(best_state)
        train_loss, train_acc = self.loss_and_accuracy(train)
        test_loss, test_acc = self.loss_and_accuracy(test)
        pred, _, _ = self.predict(test.obs)
        return {
            "epochs": epoch, "best_epoch": best_epoch, "train_acc": train_acc,
            "val_loss": best_loss, "test_acc": test_acc, "test_loss": test_loss,
            "confusion": confusion_matrix(pred, test.actions, k).tolist(),
            "n_train": len(fit_part), "n_val": len(val), "n_test": len(test),
        }
