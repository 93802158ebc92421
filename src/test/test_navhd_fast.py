"""The closed-form NavHD update (navhd_fast) stays the autograd update through what a run does to
it: checkpoint and resume, a hot-swapped model, a target sync, acting between updates."""
from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from navhd.learn.data import TransitionArrays
from navhd.learn.dqn import DQNConfig, DQNTrainer
from navhd.models import build


def _batch(seed: int = 0) -> TransitionArrays:
    rng = np.random.default_rng(seed)
    return TransitionArrays(
        rng.random((256, 8), dtype=np.float32), rng.integers(0, 4, 256),
        (rng.random(256, dtype=np.float32) - 0.5) * 300,  # errors beyond the Huber delta too
        rng.random((256, 8), dtype=np.float32), rng.random(256) < 0.2, np.zeros(256, bool))


def _trainer(fast: bool) -> DQNTrainer:
    torch.manual_seed(0)
    trainer = DQNTrainer(build("navhd"), DQNConfig(batch_size=64, fast_navhd=fast,
                                                   target_update_interval=2), seed=0)
    with torch.no_grad():  # target differs from online, so Double DQN's choice matters
        trainer.target.C.mul_(-1.5)
    trainer.observe(_batch())
    return trainer


def _round_trip(obj):
    buf = io.BytesIO()
    torch.save(obj, buf)
    buf.seek(0)
    return torch.load(buf, weights_only=True)


def _assert_same_training_state(a: DQNTrainer, b: DQNTrainer) -> None:
    for name in ("B", "b", "C"):
        pa, pb = getattr(a.model, name), getattr(b.model, name)
        assert torch.allclose(pa, pb, atol=1e-5), name
        sa, sb = a.optimizer.state[pa], b.optimizer.state[pb]
        assert float(sa["step"]) == float(sb["step"]), name
        for key in ("exp_avg", "exp_avg_sq"):
            assert torch.allclose(sa[key], sb[key], rtol=1e-4, atol=1e-7), (name, key)


def test_fast_update_resumed_from_a_checkpoint_continues_as_autograd() -> None:
    slow = _trainer(fast=False)
    for _ in range(6):
        slow.update()
    first = _trainer(fast=True)
    assert first._fast is not None
    for _ in range(3):
        first.update()
    saved = _round_trip({"model": first.model.state_dict(), "trainer": first.state_dict()})
    resumed = _trainer(fast=True)
    resumed.act(np.zeros((2, 8), np.float32), epsilon=0.0)  # binds its buffers before the load
    resumed.model.load_state_dict(saved["model"])
    resumed.load_state_dict(saved["trainer"])
    for _ in range(3):
        resumed.update()
    _assert_same_training_state(resumed, slow)


def test_fast_update_keeps_the_models_own_parameters() -> None:
    trainer = _trainer(fast=True)
    params = list(trainer.model.parameters())
    trainer.update()
    assert [id(p) for p in trainer.model.parameters()] == [id(p) for p in params]
    assert all(p is q for p, q in zip(trainer.optimizer.param_groups[0]["params"], params,
                                      strict=True))
    obs = np.random.default_rng(1).random((16, 8), dtype=np.float32)
    with torch.no_grad():
        want = trainer.model(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(trainer._fast.q_values(obs), want, rtol=1e-5, atol=1e-6)


def test_fast_acting_follows_a_hot_swapped_model() -> None:
    trainer = _trainer(fast=True)
    trainer.update()
    torch.manual_seed(7)
    other = build("navhd")
    trainer.model.load_state_dict(other.state_dict())
    obs = np.random.default_rng(2).random((64, 8), dtype=np.float32)
    with torch.no_grad():
        want = other(torch.from_numpy(obs)).argmax(dim=1).numpy()
    np.testing.assert_array_equal(trainer.act(obs, epsilon=0.0), want)


def test_fast_update_sees_the_target_sync() -> None:
    """The cached target arrays are rebuilt when the target model is overwritten."""
    fast, slow = _trainer(fast=True), _trainer(fast=False)
    for trainer in (fast, slow):
        for _ in range(2):  # the second update syncs the target (interval 2)
            trainer.update()
        with torch.no_grad():
            trainer.target.b.add_(0.5)  # and an outside write to it must be seen as well
    assert [fast.update()["loss"] for _ in range(3)] == pytest.approx(
        [slow.update()["loss"] for _ in range(3)], rel=1e-5)
    _assert_same_training_state(fast, slow)
