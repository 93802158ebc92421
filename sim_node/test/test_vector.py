"""VectorMicrobotEnv: Gymnasium's vector API, autoreset, and the same world as the single env."""

import math

import numpy as np
import pytest
from navhd_sim import MicrobotEnv, VectorMicrobotEnv

from navhd.layout import ring_layout


def test_vector_api_shapes_and_spaces():
    env = VectorMicrobotEnv(16, seed=0, num_chasers=2)
    obs, infos = env.reset(seed=0)
    assert obs.shape == (16, 8) and obs.dtype == np.float32
    assert env.single_observation_space.shape == (8,) and env.single_action_space.n == 4
    assert env.observation_space.contains(obs)
    acts = env.action_space.sample()
    obs, rew, term, trunc, infos = env.step(acts)
    assert rew.shape == term.shape == trunc.shape == (16,)
    assert infos["ranges_m"].shape == (16, 8) and infos["pose"].shape == (16, 3)
    assert infos["_distance"].all() and infos["collision"].dtype == bool
    assert np.all((obs >= 0) & (obs <= 1)) and not np.isnan(obs).any()
    with pytest.raises(ValueError):
        env.step(np.full(16, 4))
    with pytest.raises(ValueError):
        env.step(np.zeros(3, dtype=int))
    with pytest.raises(ValueError):
        env.step(np.zeros(16))  # floats are not actions


def test_next_step_autoreset():
    env = VectorMicrobotEnv(4, seed=1, num_chasers=0, max_steps=3)
    env.reset(seed=1)
    for _ in range(2):
        _, _, term, trunc, _ = env.step(np.zeros(4, dtype=int))
        assert not trunc.any()
    obs, rew, term, trunc, infos = env.step(np.zeros(4, dtype=int))
    assert trunc.all() and not term.any()
    obs, rew, term, trunc, infos = env.step(np.ones(4, dtype=int))  # the reset step
    assert np.all(rew == 0) and not term.any() and not trunc.any()
    assert np.all(infos["steps"] == 0) and np.all(infos["distance"] == 0)


def test_reset_mask_resets_only_the_masked_worlds():
    env = VectorMicrobotEnv(3, seed=2, num_chasers=0)
    env.reset(seed=2)
    env.step(np.ones(3, dtype=int))
    before = env.worlds.pose.copy()
    env.reset(options={"reset_mask": np.array([True, False, False])})
    assert not np.allclose(env.worlds.pose[0], before[0])
    np.testing.assert_array_equal(env.worlds.pose[1:], before[1:])


@pytest.mark.parametrize("profile", ["nominal", "field"])
def test_one_world_vector_env_runs_the_single_envs_episodes(profile):
    """Same seed, same actions: the batched rules and the single env's give the same episodes."""
    seed = 11
    vec = VectorMicrobotEnv(1, profile=profile, seed=seed, num_static=2)
    # the vector env runs the batched numpy rules (Worlds) even at N = 1; the single env its
    # plain-float OneWorld
    single = MicrobotEnv(profile, physics="kinematic", num_static=2)
    vobs, _ = vec.reset(seed=seed)
    sobs, _ = single.reset(seed=seed)
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(400):
        np.testing.assert_allclose(vobs[0], sobs, atol=1e-6)
        a = int(rng.integers(4))
        vobs, vr, vterm, vtrunc, vinfo = vec.step(np.array([a]))
        sobs, sr, sterm, strunc, sinfo = single.step(a)
        assert vr[0] == sr and vterm[0] == sterm and vtrunc[0] == strunc
        np.testing.assert_allclose(vinfo["pose"][0], sinfo["pose"], atol=1e-9)
        if sterm or strunc:
            episodes += 1
            sobs, _ = single.reset()
            vobs, vr, *_ = vec.step(np.array([0]))  # NEXT_STEP autoreset
            assert vr[0] == 0.0
    assert episodes >= 3


def test_pymunk_agrees_with_the_closed_form_until_contact():
    a = MicrobotEnv(physics="pymunk", num_chasers=2)  # reused: resets must not leak impulses
    b = MicrobotEnv(physics="kinematic", num_chasers=2)
    for seed in range(6):
        a.reset(seed=seed)
        b.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(300):
            act = int(rng.integers(4))
            oa, ra, ta, _, ia = a.step(act)
            ob, rb, tb, _, ib = b.step(act)
            if ta or tb:
                break
            assert math.dist(ia["pose"][:2], ib["pose"][:2]) < 1e-6
            np.testing.assert_allclose(a.chaser_positions, b.chaser_positions, atol=1e-6)
            np.testing.assert_allclose(oa, ob, atol=1e-6)
            assert ra == rb
        # Both end on the same step unless a chaser-chaser or chaser-wall contact diverged them.
        assert ta and tb


def test_vector_env_with_many_sensors_and_chasers():
    env = VectorMicrobotEnv(8, layout=ring_layout(108, fov=0.06), seed=0, num_chasers=3,
                            num_static=2)  # fmt: skip
    obs, _ = env.reset(seed=0)
    assert obs.shape == (8, 108)
    for _ in range(30):
        obs, *_ = env.step(env.action_space.sample())
    assert obs.shape == (8, 108) and np.all((obs >= 0) & (obs <= 1))


def test_same_seed_same_batch():
    def run(seed):
        env = VectorMicrobotEnv(8, seed=seed, profile="field")
        env.reset(seed=seed)
        rng = np.random.default_rng(0)
        out = [env.step(rng.integers(0, 4, 8))[0] for _ in range(100)]
        return np.stack(out)

    np.testing.assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))
