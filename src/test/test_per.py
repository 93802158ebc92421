"""Prioritized experience replay (navhd.learn.per, DQNConfig.per_*): the sum tree against brute
force, sampling probabilities, IS weights, the weighted loss on both update paths, a resume,
and the default (per_alpha = 0) being the uniform replay of before, bit for bit."""
from __future__ import annotations

import io

import numpy as np
import pytest
import torch
from torch.nn import functional as F
from toy_env import make_vector

from navhd.learn.dqn import DQNConfig, DQNTrainer, double_dqn_targets, train_loop
from navhd.learn.per import PrioritizedReplayBuffer, SumTree
from navhd.learn.replay import ReplayBuffer
from navhd.models import build


@pytest.mark.parametrize("capacity", [1, 2, 3, 8, 37, 1000])
def test_sum_tree_matches_brute_force(capacity: int) -> None:
    rng = np.random.default_rng(capacity)
    tree, leaves = SumTree(capacity), np.zeros(capacity)
    for _ in range(60):
        index = rng.integers(0, capacity, rng.integers(1, 12))  # repeats: the last one wins
        value = rng.random(len(index)) * rng.choice([1e-3, 1.0, 50.0])
        value[rng.random(len(index)) < 0.1] = 0.0
        tree.set(index, value)
        for i, v in zip(index, value, strict=True):
            leaves[i] = v
        assert tree.total == pytest.approx(leaves.sum(), rel=1e-12)
        np.testing.assert_array_equal(tree.leaves(), leaves)
        if leaves.any():
            mass = np.append(rng.random(30) * leaves.sum(), [0.0, np.nextafter(leaves.sum(), 0)])
            want = np.searchsorted(np.cumsum(leaves), mass, side="right")  # prefix <= u < ...
            got = tree.find(mass)
            # (the tree's sums and cumsum may round a mass at the very end differently)
            np.testing.assert_array_equal(got, np.minimum(want, np.flatnonzero(leaves)[-1]))
            assert (leaves[got] > 0).all()  # a zero leaf is never found


def test_sum_tree_min_ignores_unset_leaves_and_refuses_bad_priorities() -> None:
    tree = SumTree(5)
    assert tree.smallest == np.inf and tree.total == 0.0
    tree.set(np.array([3, 1]), np.array([2.0, 0.5]))
    assert tree.smallest == 0.5 and tree.total == 2.5
    for bad in (-1.0, np.nan, np.inf):
        with pytest.raises(ValueError, match="finite"):
            tree.set(np.array([0]), np.array([bad]))


def _buffer(rng: np.random.Generator, n: int, capacity: int = 64, alpha: float = 0.7,
            seed: int = 0) -> PrioritizedReplayBuffer:
    buf = PrioritizedReplayBuffer(capacity, 2, alpha=alpha, eps=0.01, seed=seed)
    obs = rng.random((n, 2), dtype=np.float32)
    buf.add(obs, rng.integers(0, 4, n), rng.normal(size=n).astype(np.float32), obs,
            np.zeros(n, bool))
    return buf


def test_sampling_frequencies_follow_the_priorities() -> None:
    rng = np.random.default_rng(0)
    buf = _buffer(rng, 10)
    td = np.linspace(0.0, 3.0, 10)
    buf.update_priorities(np.arange(10), td)
    p = (np.abs(td) + 0.01) ** 0.7
    want = p / p.sum()
    np.testing.assert_allclose(buf.probabilities(np.arange(10)), want, rtol=1e-12)
    counts = np.bincount(np.concatenate([buf.sample_indices(50) for _ in range(4000)]),
                         minlength=10)
    np.testing.assert_allclose(counts / counts.sum(), want, atol=0.004)


def test_new_transitions_get_the_largest_priority_seen() -> None:
    rng = np.random.default_rng(1)
    buf = _buffer(rng, 4)
    buf.update_priorities(np.arange(4), np.array([0.5, -7.0, 2.0, 0.0]))
    assert buf.max_priority == pytest.approx(7.01)
    obs = np.zeros((2, 2), np.float32)
    buf.add(obs, np.zeros(2, np.int64), np.zeros(2, np.float32), obs, np.zeros(2, bool))
    np.testing.assert_allclose(buf.tree.leaves()[4:6], 7.01 ** 0.7)


def test_ring_overwrite_sets_the_overwritten_slots_priorities() -> None:
    rng = np.random.default_rng(2)
    buf = _buffer(rng, 6, capacity=8)
    buf.update_priorities(np.arange(6), np.full(6, 0.09))  # p = 0.1
    buf.max_priority = 2.0
    obs = np.zeros((5, 2), np.float32)  # slots 6, 7, then 0, 1, 2
    buf.add(obs, np.zeros(5, np.int64), np.zeros(5, np.float32), obs, np.zeros(5, bool))
    np.testing.assert_allclose(buf.tree.leaves(),
                               np.array([2, 2, 2, .1, .1, .1, 2, 2]) ** 0.7)
    assert len(buf) == 8 and buf.pos == 3


def test_importance_weights_are_normalised_by_the_smallest_priority() -> None:
    rng = np.random.default_rng(3)
    buf = _buffer(rng, 20)
    buf.update_priorities(np.arange(20), rng.random(20) * 5)
    p = buf.probabilities(np.arange(20))
    for beta in (0.0, 0.4, 1.0):
        raw = (20 * p) ** -beta  # (N P(i))^-beta
        np.testing.assert_allclose(buf.weights(np.arange(20), beta), raw / raw.max(),
                                   rtol=1e-12)
    idx, w, obs, *_ = buf.sample_prioritized(16, 0.5)
    assert w.dtype == np.float32 and (w <= 1).all() and (w > 0).all()
    np.testing.assert_array_equal(obs, buf.obs.numpy()[idx])


def test_beta_is_annealed_linearly_to_one() -> None:
    trainer = DQNTrainer(build("navhd", n=16), DQNConfig(per_alpha=0.6, per_beta0=0.4,
                                                         per_beta_episodes=100), seed=0)
    for episodes, beta in ((0, 0.4), (50, 0.7), (100, 1.0), (10**4, 1.0)):
        trainer.episodes = episodes
        assert trainer.per_beta == pytest.approx(beta)
    assert DQNTrainer(build("navhd", n=16), DQNConfig(per_alpha=0.6, per_beta_episodes=0)
                      ).per_beta == 1.0


def _trainer(fast: bool, **config) -> DQNTrainer:
    torch.manual_seed(0)
    settings = {"num_envs": 4, "learning_starts": 10**9, "fast_navhd": fast,
                "target_update_interval": 2, "eps_min": 1.0, **config}
    return DQNTrainer(build("navhd", n=64), DQNConfig(**settings), seed=0)


def _filled(fast: bool, **config) -> DQNTrainer:
    """Exploration only (eps stays 1), so every trainer collects the very same replay."""
    trainer = _trainer(fast, **config)
    with torch.no_grad():  # target differs from online, so the targets are not trivial
        trainer.target.C.mul_(-3.0)
    train_loop(trainer, make_vector(4, 3), episodes=10**6, seed=3, max_env_steps=600)
    return trainer


def test_the_weighted_loss_and_priorities_agree_on_both_paths() -> None:
    fast, slow = _filled(True, per_alpha=0.6), _filled(False, per_alpha=0.6)
    replay = fast.replay
    assert isinstance(replay, PrioritizedReplayBuffer)
    # both replays hold the same rows, with the same (unequal) priorities
    td = np.random.default_rng(5).normal(size=len(replay)) * 3
    for trainer in (fast, slow):
        trainer.replay.update_priorities(np.arange(len(replay)), td)
    idx, w, obs, actions, rewards, next_obs, dones, steps = replay.sample_prioritized(64, 0.5)
    assert (w < 1).any()
    t = torch.from_numpy
    targets = double_dqn_targets(slow.model, slow.target, t(rewards), t(next_obs), t(dones),
                                 0.99)
    q = slow.model(t(obs)).gather(1, t(actions).unsqueeze(1)).squeeze(1)
    want = (F.huber_loss(q, targets, reduction="none") * t(w)).mean()
    loss, _ = fast._fast.loss_and_gradient(obs, actions, rewards, next_obs, dones, 0.99, 1.0, w)
    assert loss == pytest.approx(float(want.detach()), rel=1e-5)
    np.testing.assert_allclose(fast._fast.td_errors, (q - targets).detach().numpy(),
                               rtol=1e-5, atol=1e-4)
    want.backward()
    for got, name in zip(fast._fast.gradients(), ("B", "b", "C"), strict=True):
        np.testing.assert_allclose(got, getattr(slow.model, name).grad.numpy(), rtol=1e-4,
                                   atol=1e-6)
    # through update(): same batches, same weights, same priorities afterwards
    fast.replay.rng.bit_generator.state = slow.replay.rng.bit_generator.state
    for _ in range(5):
        assert fast.update()["loss"] == pytest.approx(slow.update()["loss"], rel=1e-4)
    # compared as the |td| + eps they store (leaf = (|td| + eps)^alpha), to the td check's
    # tolerance: near td = 0 the power turns a 1e-6 difference in |td| into 1e-4 relative
    tds = [r.replay.tree.leaves() ** (1 / r.replay.alpha) for r in (fast, slow)]
    np.testing.assert_allclose(*tds, rtol=1e-5, atol=1e-4)
    for name in ("B", "b", "C"):
        assert torch.allclose(getattr(fast.model, name), getattr(slow.model, name), atol=1e-5)


def test_unit_weights_give_the_unweighted_update_bit_for_bit() -> None:
    trainer = _filled(True)
    obs, actions, rewards, next_obs, dones, _ = trainer.replay.sample_numpy(64)
    fast = trainer._fast
    loss, q = fast.loss_and_gradient(obs, actions, rewards, next_obs, dones, 0.99, 1.0)
    grads = [g.copy() for g in fast.gradients()]
    ones = np.ones(64, np.float32)
    assert fast.loss_and_gradient(obs, actions, rewards, next_obs, dones, 0.99, 1.0,
                                  ones) == (loss, q)
    for g, want in zip(fast.gradients(), grads, strict=True):
        np.testing.assert_array_equal(g, want)


def test_prioritized_replay_changes_training_and_updates_priorities() -> None:
    def run(**config) -> DQNTrainer:
        trainer = _trainer(True, learning_starts=200, eps_min=0.1, eps_decay=0.95, **config)
        train_loop(trainer, make_vector(4, 3), episodes=10**6, seed=3, max_env_steps=1500)
        return trainer

    uniform, per = run(), run(per_alpha=0.6)
    assert uniform.updates > 100 and per.updates > 100
    assert not torch.equal(uniform.model.C, per.model.C)
    leaves = per.replay.tree.leaves()[:len(per.replay)]
    assert len(np.unique(leaves)) > 50  # priorities from TD errors, not all the initial one
    assert per.replay.max_priority > 1.0


def test_defaults_are_the_uniform_replay_of_before_bit_for_bit() -> None:
    """per_alpha = 0 (the default) is the uniform ReplayBuffer, and training with it is the
    update of before PER: the same batches, the unweighted loss, the same model."""
    config = DQNConfig()
    assert config.per_alpha == 0.0

    def run(legacy: bool) -> DQNTrainer:
        trainer = _trainer(True, learning_starts=200, eps_min=0.1, eps_decay=0.95, n_step=2)
        assert type(trainer.replay) is ReplayBuffer
        if legacy:  # update() as it was before prioritized replay
            def update() -> dict[str, float]:
                cfg = trainer.config
                obs, actions, rewards, next_obs, dones, steps = trainer.replay.sample_numpy(
                    cfg.batch_size)
                loss, q_mean = trainer._fast(obs, actions, rewards, next_obs, dones,
                                             cfg.gamma ** steps, cfg.huber_delta,
                                             cfg.max_grad_norm)
                return trainer._after_update(loss, q_mean)
            trainer.update = update  # type: ignore[method-assign]
        train_loop(trainer, make_vector(4, 3), episodes=10**6, seed=3, max_env_steps=1500)
        return trainer

    new, old = run(False), run(True)
    assert new.updates == old.updates > 100
    for name in ("B", "b", "C"):
        assert torch.equal(getattr(new.model, name), getattr(old.model, name))
    assert torch.equal(new.replay.rewards, old.replay.rewards)


def test_a_resumed_prioritized_trainer_continues_exactly() -> None:
    def fresh() -> DQNTrainer:
        return _trainer(True, learning_starts=100, eps_min=0.1, eps_decay=0.95, per_alpha=0.6,
                        per_beta_episodes=50)

    def drive(trainer: DQNTrainer, steps: int) -> list[float]:
        return [trainer.update()["loss"] for _ in range(steps)]

    straight = fresh()
    train_loop(straight, make_vector(4, 3), episodes=10**6, seed=3, max_env_steps=400)
    buf = io.BytesIO()
    torch.save({"model": straight.model.state_dict(), "trainer": straight.state_dict()}, buf)
    want = drive(straight, 30)
    buf.seek(0)
    saved = torch.load(buf, weights_only=True)
    resumed = fresh()
    resumed.model.load_state_dict(saved["model"])
    resumed.load_state_dict(saved["trainer"])
    assert drive(resumed, 30) == want
    np.testing.assert_array_equal(resumed.replay.tree.leaves(), straight.replay.tree.leaves())


def test_a_uniform_replays_state_loads_into_a_prioritized_one() -> None:
    rng = np.random.default_rng(4)
    uniform = ReplayBuffer(16, 2)
    obs = rng.random((5, 2), dtype=np.float32)
    uniform.add(obs, np.zeros(5, np.int64), np.zeros(5, np.float32), obs, np.zeros(5, bool))
    per = PrioritizedReplayBuffer(16, 2, alpha=0.6)
    per.load_state_dict(uniform.state_dict())
    assert len(per) == 5 and per.tree.total == pytest.approx(5.0)
    with pytest.raises(ValueError, match="alpha"):
        PrioritizedReplayBuffer(16, 2, alpha=0.5).load_state_dict(per.state_dict())


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="per_alpha"):
        DQNTrainer(build("navhd", n=16), DQNConfig(per_alpha=-0.1))
    with pytest.raises(ValueError, match="per_beta0"):
        DQNTrainer(build("navhd", n=16), DQNConfig(per_alpha=0.6, per_beta0=1.5))
    with pytest.raises(ValueError, match="without gradients"):
        DQNTrainer(build("reacthd", d=8, k=4), DQNConfig(per_alpha=0.6))
