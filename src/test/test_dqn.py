"""Double DQN: the target (eq. 5), terminal handling, replay wrap-around, learning, determinism."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn
from toy_env import make_vector

from navhd.learn.data import DataError, TransitionArrays
from navhd.learn.dqn import DQNConfig, DQNTrainer, double_dqn_targets, epsilon_at, train_loop
from navhd.learn.evaluate import evaluate
from navhd.learn.replay import ReplayBuffer
from navhd.models import build, rl_models


class FixedQ(nn.Module):
    """Q-values given per next-state row: lets the test write down both nets' outputs."""

    def __init__(self, table: list[list[float]]) -> None:
        super().__init__()
        self.table = torch.tensor(table)

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return self.table[s[:, 0].long()]


def test_double_dqn_target_matches_hand_computation() -> None:
    online = FixedQ([[1.0, 5.0, 2.0], [0.0, 0.0, 9.0]])
    target = FixedQ([[7.0, 3.0, 8.0], [4.0, 6.0, 1.0]])
    next_obs = torch.tensor([[0.0], [1.0]])
    rewards = torch.tensor([1.0, -2.0])
    y = double_dqn_targets(online, target, rewards, next_obs, torch.zeros(2), gamma=0.9)
    # online picks a=1 (5.0) then a=2 (9.0); the target values them 3.0 and 1.0 (not its max 8/6)
    assert y.tolist() == pytest.approx([1.0 + 0.9 * 3.0, -2.0 + 0.9 * 1.0])


def test_terminal_transitions_do_not_bootstrap() -> None:
    online = FixedQ([[1.0, 5.0]])
    target = FixedQ([[7.0, 3.0]])
    y = double_dqn_targets(online, target, torch.tensor([-100.0, 1.0]), torch.zeros(2, 1),
                           torch.tensor([1.0, 0.0]), gamma=0.99)
    assert y.tolist() == pytest.approx([-100.0, 1.0 + 0.99 * 3.0])


def test_truncated_transitions_still_bootstrap() -> None:
    trainer = DQNTrainer(build("navhd", n=16, d=2, k=2), DQNConfig(buffer_size=4), seed=0)
    trainer.observe(TransitionArrays(
        np.full((2, 2), 0.5, np.float32), np.array([0, 1]), np.array([1.0, 1.0], np.float32),
        np.full((2, 2), 0.5, np.float32), np.array([True, False]), np.array([False, True])))
    assert trainer.replay.dones[:2].tolist() == [1.0, 0.0]


def test_replay_buffer_wraps_and_keeps_the_newest() -> None:
    buf = ReplayBuffer(capacity=5, obs_dim=1, seed=0)
    for start in (0, 3, 6):  # 9 transitions into 5 slots, the second and third batch wrap
        ids = np.arange(start, start + 3)
        buf.add(ids[:, None] / 10, ids, ids.astype(np.float32), ids[:, None] / 10,
                np.zeros(3, bool))
    assert len(buf) == 5 and buf.pos == 4
    assert sorted(buf.actions.tolist()) == [4, 5, 6, 7, 8]
    assert buf.actions.tolist() == [5, 6, 7, 8, 4]  # slot = step index mod capacity
    batch = buf.sample(64)
    assert set(batch.actions.tolist()) <= {4, 5, 6, 7, 8}
    assert torch.allclose(batch.obs[:, 0], batch.actions.float() / 10)
    assert batch._fields == ("obs", "actions", "rewards", "next_obs", "dones", "steps")
    assert batch.steps.tolist() == [1.0] * 64  # added without steps: 1-step rows


def test_replay_buffer_batch_larger_than_capacity() -> None:
    buf = ReplayBuffer(capacity=3, obs_dim=1)
    ids = np.arange(7)
    buf.add(ids[:, None] / 10, ids, ids.astype(np.float32), ids[:, None] / 10, np.zeros(7, bool))
    assert sorted(buf.actions.tolist()) == [4, 5, 6]


def test_replay_sampling_is_uniform_and_resumes_its_stream() -> None:
    buf = ReplayBuffer(capacity=50, obs_dim=1, seed=3)
    ids = np.arange(50)
    buf.add(ids[:, None] / 100, ids, ids.astype(np.float32), ids[:, None] / 100,
            np.zeros(50, bool))
    counts = np.bincount(np.concatenate([buf.sample_numpy(64)[1] for _ in range(400)]),
                         minlength=50)
    assert counts.min() > 0.8 * counts.mean() and counts.max() < 1.2 * counts.mean()
    for _ in range(70):  # stop inside a block of pre-drawn floats, not at its start
        buf.sample(64)
    saved = buf.state_dict()
    want = [buf.sample_numpy(64)[1] for _ in range(100)]  # crosses into the next block
    resumed = ReplayBuffer(capacity=50, obs_dim=1, seed=99)
    resumed.load_state_dict(saved)
    for expected in want:
        np.testing.assert_array_equal(resumed.sample(64).actions.numpy(), expected)


def test_observe_refuses_bad_transitions() -> None:
    trainer = DQNTrainer(build("navhd", n=16, d=2, k=4), seed=0)
    good = dict(obs=np.full((1, 2), 0.5, np.float32), actions=np.array([1]),
                rewards=np.array([1.0], np.float32), next_obs=np.full((1, 2), 0.5, np.float32),
                terminated=np.array([False]), truncated=np.array([False]))
    with pytest.raises(DataError, match="NaN"):
        trainer.observe(TransitionArrays(**{**good, "obs": np.array([[np.nan, 0.5]])}))
    with pytest.raises(DataError, match="3 sensors, expected 2"):
        trainer.observe(TransitionArrays(**{**good, "next_obs": np.full((1, 3), 0.5)}))
    with pytest.raises(ValueError, match="out of range"):
        trainer.observe(TransitionArrays(**{**good, "actions": np.array([7])}))
    assert len(trainer.replay) == 0


def test_epsilon_schedule() -> None:
    cfg = DQNConfig()
    assert epsilon_at(cfg, 0) == 1.0
    assert epsilon_at(cfg, 10) == pytest.approx(0.999 ** 10)
    assert epsilon_at(cfg, 100_000) == 0.1


def test_target_model_syncs_every_interval() -> None:
    torch.manual_seed(0)
    trainer = DQNTrainer(build("navhd", n=16, d=2, k=2),
                         DQNConfig(batch_size=4, target_update_interval=3), seed=0)
    rng = np.random.default_rng(0)
    trainer.observe(TransitionArrays(
        rng.random((8, 2), dtype=np.float32), rng.integers(0, 2, 8),
        rng.random(8, dtype=np.float32), rng.random((8, 2), dtype=np.float32),
        np.zeros(8, bool), np.zeros(8, bool)))
    before = trainer.target.C.clone()
    trainer.update()
    trainer.update()
    assert torch.equal(trainer.target.C, before)
    trainer.update()
    assert torch.equal(trainer.target.C, trainer.model.C)


def test_imitation_only_model_is_refused() -> None:
    with pytest.raises(ValueError, match="imitation baseline"):
        DQNTrainer(build("onlinehd", n=100))


def _train(name: str, episodes: int, seed: int = 0, profile: str = "nominal"):
    torch.manual_seed(seed)
    model = build(name, d=8, k=4, **({"n": 1000} if name.startswith("reacthd") else {}))
    cfg = DQNConfig(eps_decay=0.99, learning_starts=500, num_envs=4)
    trainer = DQNTrainer(model, cfg, seed=seed)
    env, eval_env = make_vector(4, seed, profile), make_vector(10, seed, profile)
    rows = []

    def on_eval() -> None:
        stats = evaluate(lambda o: trainer.act(o, 0.0), eval_env, 10, seed=123,
                         history=model.history)
        rows.append((trainer.episodes, trainer.env_steps, stats["reward_mean"]))

    on_eval()
    train_loop(trainer, env, episodes=episodes, seed=seed, eval_every=150, on_eval=on_eval)
    return rows


# Episodes per model: fewer than 600 where that still clears the bar below by far. Measured
# over seeds 0-3 (best evaluation so far, against a bar of about -49.6): dnn-qual at 300
# episodes scored 30.3..33.0, dnn at 450 29.2..33.0, reacthd and reacthd-qual at 300 13.4..25.2.
# The others keep 600: ldc's seed 2 scored -47.6 at 300 and -61.4 at 450, and the navhd variants
# are still near chance at 300 (they take seconds anyway).
LEARN_EPISODES = {"dnn": 450, "dnn-qual": 300, "reacthd": 300, "reacthd-qual": 300}


@pytest.mark.parametrize("name", rl_models())
def test_every_model_learns_the_toy_task_with_dqn(name: str) -> None:
    rows = _train(name, episodes=LEARN_EPISODES.get(name, 600))
    rng = np.random.default_rng(0)
    chance = evaluate(lambda o: rng.integers(0, 4, len(o)), make_vector(10, 0), 10, seed=123)
    assert chance["reward_mean"] < -90  # random actions collide within a few steps
    # +50 over chance: most evaluation episodes end without a collision
    assert max(r[2] for r in rows[1:]) > chance["reward_mean"] + 50.0, rows
    if name == "navhd":
        # standing still scores 0, the best policy about 36: beating 15 takes driving and turning
        assert max(r[2] for r in rows[1:]) > 15.0, rows


def test_same_step_autoreset_env_learns_too() -> None:
    rows = _train("navhd", episodes=600, profile="same_step")
    assert max(r[2] for r in rows[1:]) > 5.0, rows


def test_a_seed_reproduces_a_run_exactly() -> None:
    run = _train("navhd", episodes=300, seed=3)
    assert _train("navhd", episodes=300, seed=3) == run
    assert _train("navhd", episodes=300, seed=4) != run


def test_fast_numpy_navhd_update_equals_autograd() -> None:
    rng = np.random.default_rng(0)
    batch = TransitionArrays(
        rng.random((64, 8), dtype=np.float32), rng.integers(0, 4, 64),
        (rng.random(64, dtype=np.float32) - 0.5) * 300,  # some errors beyond the Huber delta
        rng.random((64, 8), dtype=np.float32), rng.random(64) < 0.2, np.zeros(64, bool))
    trainers = []
    for analytic in (True, False):
        torch.manual_seed(0)
        trainer = DQNTrainer(build("navhd"), DQNConfig(batch_size=64, fast_navhd=analytic,
                                                       target_update_interval=2), seed=0)
        with torch.no_grad():  # target differs from online, so Double DQN's choice matters
            trainer.target.C.mul_(-1.5)
        trainer.observe(batch)
        losses = [trainer.update()["loss"] for _ in range(3)]
        trainers.append((trainer, losses))
    (fast, fast_losses), (slow, slow_losses) = trainers
    assert fast._fast is not None and slow._fast is None
    assert fast_losses == pytest.approx(slow_losses, rel=1e-5)
    for name in ("B", "b", "C"):
        assert torch.allclose(getattr(fast.model, name), getattr(slow.model, name),
                              atol=1e-5), name
