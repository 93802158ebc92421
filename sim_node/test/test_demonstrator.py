"""The scripted demonstrator survives much longer than a random policy."""

import numpy as np
import pytest
from navhd_sim import MicrobotEnv

from navhd.demonstrator import ScriptedDemonstrator
from navhd.layout import ring_layout


def mean_steps(env, policy, seeds):
    lengths = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        while True:
            obs, _, terminated, truncated, info = env.step(policy(obs))
            if terminated or truncated:
                break
        lengths.append(info["steps"])
    return float(np.mean(lengths))


def test_demonstrator_outlives_random_by_far():
    env = MicrobotEnv(physics="kinematic")
    demo = ScriptedDemonstrator(env.layout)
    rng = np.random.default_rng(0)
    seeds = range(12)
    demo_steps = mean_steps(env, lambda o: demo.act(o, normalized=True), seeds)
    random_steps = mean_steps(env, lambda o: int(rng.integers(4)), seeds)
    assert demo_steps > 3.0 * random_steps, (demo_steps, random_steps)


def test_demonstrator_never_hits_a_wall_without_chasers():
    env = MicrobotEnv(physics="kinematic", num_chasers=0, max_steps=600)
    demo = ScriptedDemonstrator(env.layout)
    assert mean_steps(env, demo.act, range(3)) == 600


def test_demonstrator_reads_metres_or_observations_and_any_layout():
    env = MicrobotEnv(layout=ring_layout(108, fov=0.06), physics="kinematic")
    demo = ScriptedDemonstrator(env.layout)
    obs, info = env.reset(seed=0)
    a_obs = demo.act(obs, normalized=True)
    demo.reset()
    assert demo.act(info["ranges_m"].astype(np.float64), normalized=False) == a_obs
    demo.reset()
    assert demo.act(obs) == a_obs  # float32 in [0, 1] is taken as an observation
    with pytest.raises(ValueError):
        demo.act(np.zeros(8))


def test_act_batch_equals_one_demonstrator_per_env():
    from navhd_sim import VectorMicrobotEnv

    vec = VectorMicrobotEnv(6, seed=0)
    batch = ScriptedDemonstrator(vec.layout)
    singles = [ScriptedDemonstrator(vec.layout) for _ in range(6)]
    obs, _ = vec.reset(seed=0)
    done = np.zeros(6, dtype=bool)
    for _ in range(300):
        batch.reset(rows=done)
        for i in np.flatnonzero(done):
            singles[i].reset()
        acts = batch.act_batch(obs, normalized=True)
        assert acts.tolist() == [
            d.act(o, normalized=True) for d, o in zip(singles, obs, strict=True)
        ]
        obs, _, term, trunc, _ = vec.step(acts)
        done = term | trunc
    with pytest.raises(ValueError):
        batch.act_batch(obs[:, :5])
