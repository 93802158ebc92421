"""The nested-prefix loss (DQNConfig.prefix_weight): off by default, the closed-form update equals
autograd with it on, and it is refused where it cannot apply."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from navhd.learn.data import TransitionArrays
from navhd.learn.dqn import (
    DQNConfig,
    DQNTrainer,
    double_dqn_targets,
    prefix_loss,
    prefix_terms,
)
from navhd.models import build


def _batch(seed: int, size: int) -> TransitionArrays:
    rng = np.random.default_rng(seed)
    return TransitionArrays(
        rng.random((size, 8), dtype=np.float32), rng.integers(0, 4, size),
        (rng.random(size, dtype=np.float32) - 0.5) * 300,  # beyond the Huber delta too
        rng.random((size, 8), dtype=np.float32), rng.random(size) < 0.2, np.zeros(size, bool))


def _trainer(fast: bool, **config) -> DQNTrainer:
    torch.manual_seed(0)
    settings = {"batch_size": 64, "fast_navhd": fast, **config}
    trainer = DQNTrainer(build("navhd"), DQNConfig(**settings), seed=0)
    with torch.no_grad():
        trainer.target.C.mul_(-1.5)
    trainer.observe(_batch(0, 256))
    return trainer


def test_prefix_terms_default_off_and_doubling() -> None:
    assert prefix_terms(256, DQNConfig()) == []
    terms = prefix_terms(256, DQNConfig(prefix_weight=0.6, prefix_dims=32))
    assert [m for m, _ in terms] == [32, 64, 128]
    assert sum(w for _, w in terms) == pytest.approx(0.6)
    with pytest.raises(ValueError, match="prefix_dims"):
        prefix_terms(256, DQNConfig(prefix_weight=1.0, prefix_dims=256))
    with pytest.raises(ValueError, match="prefix_weight"):
        prefix_terms(256, DQNConfig(prefix_weight=-1.0))


def test_prefix_scores_of_all_dimensions_are_the_scores() -> None:
    torch.manual_seed(1)
    model = build("navhd")
    s = torch.rand(5, 8)
    torch.testing.assert_close(model.prefix_scores(s, model.n), model(s))
    half = model.prefix_scores(s, 128)
    want = model.encode(s)[:, :128] @ model.C[:, :128].T * 2
    torch.testing.assert_close(half, want)
    with pytest.raises(ValueError, match="prefix"):
        model.prefix_scores(s, 0)


@pytest.mark.parametrize("prefix_dims", [32, 100])
def test_fast_prefix_gradient_equals_autograd(prefix_dims: int) -> None:
    cfg = {"prefix_weight": 0.75, "prefix_dims": prefix_dims}
    fast, slow = _trainer(True, **cfg), _trainer(False, **cfg)
    obs, actions, rewards, next_obs, terminated, _ = _batch(5, 64)
    dones = terminated.astype(np.float32)
    loss, _ = fast._fast.loss_and_gradient(obs, actions, rewards, next_obs, dones, 0.99, 1.0)

    t = torch.from_numpy
    y = double_dqn_targets(slow.model, slow.target, t(rewards), t(next_obs), t(dones), 0.99)
    taken = t(actions).unsqueeze(1)
    loss_t = F.huber_loss(slow.model(t(obs)).gather(1, taken).squeeze(1), y)
    loss_t = loss_t + prefix_loss(slow.model, t(obs), slow.prefixes)
    loss_t.backward()
    assert loss == pytest.approx(float(loss_t.detach()), rel=1e-5)
    plain = _trainer(True)
    plain_loss, _ = plain._fast.loss_and_gradient(obs, actions, rewards, next_obs, dones, 0.99,
                                                  1.0)
    assert loss > plain_loss + 1e-3  # the prefix terms are really in it
    for name, grad in zip(("B", "b", "C"), fast._fast.gradients(), strict=True):
        want = getattr(slow.model, name).grad.numpy()
        np.testing.assert_allclose(grad, want, rtol=1e-4, atol=1e-6 * np.abs(want).max(),
                                   err_msg=name)


def test_prefix_loss_changes_training_and_is_seeded() -> None:
    runs = []
    for weight in (0.0, 0.5, 0.5):
        trainer = _trainer(True, prefix_weight=weight)
        for _ in range(5):
            trainer.update()
        runs.append(trainer.model.C.detach().clone())
    assert not torch.equal(runs[0], runs[1])
    assert torch.equal(runs[1], runs[2])


def test_prefix_loss_needs_navhd() -> None:
    with pytest.raises(ValueError, match="NavHD"):
        DQNTrainer(build("dnn", d=8, k=4), DQNConfig(prefix_weight=0.5))
