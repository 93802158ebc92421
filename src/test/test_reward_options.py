"""The progress reward (DQNConfig.progress_reward): train_loop stores r + c * (metres travelled
in the step); the episodes' reported rewards stay the env's own; 0 (the default) stores the
env's reward exactly, as before."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from toy_env import make_vector

from navhd.learn.dqn import DQNConfig, DQNTrainer, train_loop
from navhd.learn.envs import EpisodeStats, VectorStepper
from navhd.models import build


def _run(progress_reward: float, steps: int = 600, **config) -> tuple[DQNTrainer,
                                                                      list[EpisodeStats]]:
    torch.manual_seed(0)
    settings = {"num_envs": 4, "learning_starts": 10**9, "eps_min": 1.0, **config}
    trainer = DQNTrainer(build("navhd", n=32), DQNConfig(progress_reward=progress_reward,
                                                         **settings), seed=0)
    episodes: list[EpisodeStats] = []
    train_loop(trainer, make_vector(4, 3), episodes=10**6, seed=3, max_env_steps=steps,
               on_episode=episodes.append)
    return trainer, episodes


def _stored(trainer: DQNTrainer) -> tuple[np.ndarray, np.ndarray]:
    n = len(trainer.replay)
    return trainer.replay.actions[:n].numpy(), trainer.replay.rewards[:n].numpy()


def test_progress_is_each_steps_change_of_the_episodes_distance() -> None:
    # the toy env moves 0.15 on FORWARD (action 1) and nowhere otherwise
    stepper = VectorStepper(make_vector(3, 1), seed=1, track_progress=True)
    rng = np.random.default_rng(0)
    seen = 0
    for _ in range(300):
        actions = rng.integers(0, 4, 3)
        result = stepper.step(actions)
        np.testing.assert_allclose(result.progress,
                                   np.where(actions[result.valid] == 1, 0.15, 0.0), atol=1e-12)
        seen += int((~result.valid).sum())
    assert seen > 0, "episodes ended and reset inside the window"
    assert VectorStepper(make_vector(3, 1), seed=1).step(np.ones(3, np.int64)).progress is None


def test_stored_rewards_get_the_bonus_per_metre_and_reported_rewards_do_not() -> None:
    plain, plain_episodes = _run(0.0)
    shaped, shaped_episodes = _run(20.0)
    actions, rewards = _stored(plain)
    shaped_actions, shaped_rewards = _stored(shaped)
    np.testing.assert_array_equal(actions, shaped_actions)  # same exploration, same rows
    bonus = np.where(actions == 1, np.float32(20.0) * 0.15, 0.0).astype(np.float32)
    np.testing.assert_allclose(shaped_rewards, rewards + bonus, rtol=1e-6, atol=1e-5)
    assert (shaped_rewards != rewards).sum() > 100
    # the episode stats (training logs) stay the env's reward
    assert shaped_episodes == plain_episodes and len(plain_episodes) > 10


def test_the_bonus_goes_into_n_step_returns() -> None:
    plain, _ = _run(0.0, n_step=3)
    shaped, _ = _run(20.0, n_step=3)
    n = len(plain.replay)
    assert n == len(shaped.replay) and set(plain.replay.steps[:n].tolist()) == {1.0, 2.0, 3.0}
    assert not torch.equal(plain.replay.rewards[:n], shaped.replay.rewards[:n])
    assert (shaped.replay.rewards[:n] >= plain.replay.rewards[:n] - 1e-4).all()


def test_progress_reward_changes_training() -> None:
    plain, _ = _run(0.0, steps=1500, learning_starts=200, eps_min=0.1, eps_decay=0.95)
    shaped, _ = _run(20.0, steps=1500, learning_starts=200, eps_min=0.1, eps_decay=0.95)
    assert plain.updates > 100
    assert not torch.equal(plain.model.C, shaped.model.C)


def test_default_stores_the_envs_reward_exactly() -> None:
    assert DQNConfig().progress_reward == 0.0
    trainer, _ = _run(0.0)
    stepper = VectorStepper(make_vector(4, 3), seed=3)
    rng = np.random.default_rng(0)  # the trainer's exploration stream (eps = 1)
    rewards = []
    while sum(map(len, rewards)) < len(trainer.replay):
        u = rng.random((2, 4))
        rewards.append(stepper.step((u[1] * 4).astype(np.int64)).transitions.rewards)
    np.testing.assert_array_equal(_stored(trainer)[1], np.concatenate(rewards))


def test_an_env_without_distance_is_refused() -> None:
    stepper = VectorStepper(make_vector(2, 0), seed=0, track_progress=True)
    stepper.env.step = lambda a: (np.zeros((2, 8), np.float32), np.zeros(2), np.zeros(2, bool),
                                  np.zeros(2, bool), {})
    with pytest.raises(ValueError, match="distance"):
        stepper.step(np.zeros(2, np.int64))
