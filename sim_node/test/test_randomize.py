"""Domain randomization: samples in range, different per episode, repeated by the seed."""

import numpy as np
import pytest
from navhd_sim.env import MicrobotEnv
from navhd_sim.profiles import HELDOUT, PROFILES, get_profile
from navhd_sim.randomize import CHOICES, INTEGERS, UNIFORM, sample_config
from navhd_sim.vector_env import VectorMicrobotEnv


def _episode_configs(seed: int, num_envs: int = 4, steps: int = 300,
                     profile: str = "randomized") -> list:
    """Every sub-env's config at each of its resets, in the order they happened."""
    env = VectorMicrobotEnv(num_envs, profile=profile, seed=seed)
    env.reset(seed=seed)
    seen = list(env.worlds.configs)
    rng = np.random.default_rng(0)  # the actions' own generator: fixed, not the env's
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(rng.integers(0, 4, num_envs))
        before = list(env.worlds.configs)
        if (term | trunc).any():
            env.step(rng.integers(0, 4, num_envs))  # NEXT_STEP autoreset draws the new worlds
            seen += [c for c, b in zip(env.worlds.configs, before, strict=True) if c is not b]
    return seen


def test_samples_stay_in_their_ranges():
    rng = np.random.default_rng(3)
    base = get_profile("randomized")
    for _ in range(500):
        cfg = sample_config(base, rng)
        for name, (lo, hi) in UNIFORM.items():
            assert lo <= getattr(cfg, name) <= hi, name
        for name, (lo, hi) in INTEGERS.items():
            assert isinstance(getattr(cfg, name), int) and lo <= getattr(cfg, name) <= hi
        for name, options in CHOICES.items():
            assert getattr(cfg, name) in options
        assert cfg.num_chasers == base.num_chasers and cfg.max_steps == base.max_steps


def test_ranges_are_covered_not_collapsed():
    rng = np.random.default_rng(4)
    cfgs = [sample_config(get_profile("randomized"), rng) for _ in range(400)]
    for name, (lo, hi) in UNIFORM.items():
        values = np.array([getattr(c, name) for c in cfgs])
        assert values.min() < lo + 0.1 * (hi - lo) and values.max() > hi - 0.1 * (hi - lo), name
    for name, (lo, hi) in INTEGERS.items():
        assert {getattr(c, name) for c in cfgs} == set(range(lo, hi + 1)), name
    for name, options in CHOICES.items():
        assert {getattr(c, name) for c in cfgs} == set(options), name


def test_episodes_differ_and_the_seed_repeats_them():
    first, again, other = _episode_configs(7), _episode_configs(7), _episode_configs(8)
    assert len(first) > 4  # the initial worlds and at least one reset's new world
    assert first == again  # dataclass equality: every sampled field the same
    keys = {(c.arena_width, c.chase_speed) for c in first}
    assert len(keys) == len(first)  # every episode got a world of its own
    assert first[: len(other)] != other[: len(first)]


def test_the_mix_plays_about_half_its_episodes_in_the_nominal_world():
    base = get_profile("randomized-mix")
    configs = _episode_configs(5, num_envs=8, steps=1500, profile="randomized-mix")
    nominal = [c for c in configs if c == base]  # the profile's own values: no draw
    assert len(configs) > 40
    assert 0.3 < len(nominal) / len(configs) < 0.7, (len(nominal), len(configs))
    drawn = [c for c in configs if c != base]
    assert len({(c.arena_width, c.chase_speed) for c in drawn}) == len(drawn)
    assert configs == _episode_configs(5, num_envs=8, steps=1500, profile="randomized-mix")
    with pytest.raises(ValueError, match="vector env"):
        MicrobotEnv(profile="randomized-mix")


def test_randomized_episodes_run_in_their_own_worlds():
    env = VectorMicrobotEnv(3, profile="randomized", seed=1)
    obs, info = env.reset(seed=1)
    assert obs.shape == (3, 8) and obs.dtype == np.float32
    for i, cfg in enumerate(env.worlds.configs):
        x, y, _ = info["pose"][i]
        assert 0 < x < cfg.arena_width and 0 < y < cfg.arena_height
        assert env.worlds.worlds[i].statics.shape[1] == cfg.num_static
        assert env.worlds.worlds[i].pending.shape[1] == cfg.control_latency


def test_randomized_is_vector_only():
    with pytest.raises(ValueError, match="vector env"):
        MicrobotEnv(profile="randomized")


def test_heldout_profiles_are_named_and_run():
    assert set(HELDOUT) == {"heldout-wide", "heldout-tight", "heldout-fast", "heldout-crowd"}
    assert all(name in PROFILES for name in HELDOUT)
    for name in HELDOUT:
        env = VectorMicrobotEnv(2, profile=name, seed=0)
        env.reset(seed=0)
        obs, reward, *_ = env.step(np.ones(2, dtype=np.int64))
        assert obs.shape == (2, 8) and reward.shape == (2,)
    # each leaves the training ranges where its comment says
    assert HELDOUT["heldout-wide"].arena_width > UNIFORM["arena_width"][1]
    assert HELDOUT["heldout-wide"].num_static > INTEGERS["num_static"][1]
    assert HELDOUT["heldout-tight"].arena_width < UNIFORM["arena_width"][0]
    assert HELDOUT["heldout-fast"].chase_speed > UNIFORM["chase_speed"][1]
    assert HELDOUT["heldout-crowd"].num_chasers == 2
