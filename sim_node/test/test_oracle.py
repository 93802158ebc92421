"""The full-state search oracle: reads the worlds without changing them, repeats with its seed,
and survives where a blind policy does not."""

import numpy as np
import pytest
from navhd_sim.oracle import Oracle, plans
from navhd_sim.vector_env import VectorMicrobotEnv

from navhd.learn.evaluate import run_episodes


def _short_env(profile: str = "nominal", **overrides) -> VectorMicrobotEnv:
    return VectorMicrobotEnv(4, profile=profile, seed=5, max_steps=120, **overrides)


def test_plans_cover_every_first_action_and_hold_the_second():
    p = plans(10)
    assert p.shape == (48, 10)
    assert sorted(set(p[:, 0].tolist())) == [0, 1, 2, 3]
    assert (p[:12, 0] == 0).all() and (p[12:24, 0] == 1).all()  # first action major
    assert all(len(set(row[8:].tolist())) == 1 for row in p)


def test_planning_leaves_the_env_untouched():
    env = _short_env("field")
    env.reset(seed=5)
    before = {k: np.copy(getattr(env.worlds, k)) for k in ("pose", "circles", "pending")}
    state = env.np_random.bit_generator.state
    Oracle(env, horizon=6, samples=2).act_batch(np.zeros((4, 8), np.float32))
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(env.worlds, k), v)
    assert env.np_random.bit_generator.state == state  # the env's own draws are not touched


def test_oracle_survives_short_episodes_a_stop_free_blind_policy_does_not():
    env = _short_env(start_in_chase=True)
    oracle = Oracle(env, horizon=12, samples=2, seed=0)
    ours = run_episodes(oracle.act_batch, env, 4, seed=5)
    blind = run_episodes(lambda obs: np.ones(len(obs), np.int64), _short_env(start_in_chase=True),
                         4, seed=5)
    assert sum(s.collision for s in ours) == 0
    assert min(s.distance for s in ours) > 2.0  # it moves (0.2 m/s x 24 s = 4.8 m at most)
    assert sum(s.collision for s in blind) >= 3  # straight ahead runs into a wall


def test_same_seed_same_episodes_and_randomized_worlds_work():
    def play(seed):
        env = VectorMicrobotEnv(2, profile="randomized", seed=9, max_steps=60)
        return run_episodes(Oracle(env, horizon=8, samples=2, seed=seed).act_batch, env, 2, 9)

    assert play(1) == play(1)


def test_bad_arguments():
    env = _short_env()
    with pytest.raises(ValueError, match="aggregate"):
        Oracle(env, aggregate="best")
    with pytest.raises(ValueError, match="worlds"):
        Oracle(object())
