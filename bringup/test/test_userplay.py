"""The user-play dataset (Fig. 5a): one seeded session, read by every sensor layout.

Sessions here are the real simulator's (pymunk, nominal); the 6-minute one is shared by the
module (about a second for two layouts).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from navhd_bringup.cli.envs import sim_layout
from navhd_bringup.experiments import userplay
from navhd_bringup.experiments.userplay import (
    SimulatedUser,
    UserModel,
    dataset_path,
    ensure_dataset,
    record_session,
)
from navhd_sim.env import MicrobotEnv
from navhd_sim.geometry import SensorModel
from navhd_sim.world import CHASE, WALK

from navhd.learn.data import DataError
from navhd.learn.files import load_imitation

SEED = 3


@pytest.fixture(scope="module")
def session() -> dict:
    return record_session(SEED, 6.0, {8: sim_layout(8), 16: sim_layout(16)})


def _meta(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return json.loads(z["meta"].item())


# ---------------------------------------------------------------- the session


def test_session_is_six_minutes_at_5hz_walk_then_chase_with_pauses(session):
    n = 6 * 60 * 5
    phase, paused = session["phase"], session["paused"]
    assert len(session["actions"]) == len(phase) == n
    # The chaser ran the held phase at every step, resets included.
    assert (phase[: n // 2] == WALK).all() and (phase[n // 2:] == CHASE).all()
    assert not paused[: n // 2].any()
    chase_paused = paused[n // 2:]
    assert 0.05 < chase_paused.mean() < 0.6  # sporadic pauses, not a standstill
    starts = np.flatnonzero(np.diff(chase_paused.astype(int)) == 1)
    assert len(starts) >= 5


def test_collisions_reset_the_episode_and_the_session_goes_on(session):
    episode, stats = session["episode"], session["stats"]
    assert stats["collisions"] >= 1 and stats["episodes"] == stats["collisions"] + 1
    assert stats["collisions_walk"] + stats["collisions_chase"] == stats["collisions"]
    steps = np.diff(episode)
    assert set(np.unique(steps)) <= {0, 1} and episode[-1] == stats["episodes"] - 1


def test_every_layout_reads_the_same_trajectory(session):
    # Recording more layouts must not change the session: the same keys, the same 8-sensor view.
    alone = record_session(SEED, 6.0, {8: sim_layout(8)})
    assert np.array_equal(alone["actions"], session["actions"])
    assert np.array_equal(alone["obs"][8], session["obs"][8])
    assert session["obs"][16].shape == (1800, 16)
    # sim_layout(16)'s even sensors are sim_layout(8)'s (same yaw, same place): same readings.
    for i in range(8):
        assert np.allclose(session["obs"][16][:, 2 * i], session["obs"][8][:, i])


def test_the_user_differs_from_the_demonstrator_but_mostly_agrees(session):
    counts = session["stats"]["action_counts"]
    assert counts["walk"][0] == counts["chase"][0] == 0  # the demonstrator never stops
    assert sum(counts["walk"]) + sum(counts["chase"]) == 1800
    assert all(c > 50 for c in counts["walk"][1:] + counts["chase"][1:])


# ---------------------------------------------------------------- the simulated user


def _views(n: int, seed: int = 0) -> list[np.ndarray]:
    env = MicrobotEnv("nominal", layout=UserModel().view_layout(), physics="kinematic")
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    views = [obs]
    for _ in range(n - 1):
        obs, _, term, trunc, _ = env.step(int(rng.integers(1, 4)))
        if term or trunc:
            obs, _ = env.reset()
        views.append(obs)
    return views


def test_a_perfect_user_is_the_demonstrator_one_frame_late():
    views = _views(200)
    perfect = UserModel(slow_prob=0.0, late_prob=0.0, miss_prob=0.0)
    user = SimulatedUser(perfect, np.random.default_rng(0))
    keys = [user.key(v, t) for t, v in enumerate(views)]
    demo = SimulatedUser(perfect, np.random.default_rng(0)).demo
    expected = [demo.act(views[max(t - 1, 0)], normalized=True) for t in range(len(views))]
    assert keys == expected


def test_a_user_who_misses_every_change_holds_the_first_key():
    views = _views(200)
    user = SimulatedUser(UserModel(miss_prob=1.0, late_prob=0.0), np.random.default_rng(0))
    keys = {user.key(v, t) for t, v in enumerate(views)}
    assert len(keys) == 1


def test_late_presses_lag_the_perfect_user():
    views = _views(300)
    perfect = UserModel(slow_prob=0.0, late_prob=0.0, miss_prob=0.0)
    late = UserModel(slow_prob=0.0, late_prob=1.0, miss_prob=0.0, late_frames=(2, 2))
    a = [SimulatedUser(perfect, np.random.default_rng(1)).key(v, t) for t, v in enumerate(views)]
    user = SimulatedUser(late, np.random.default_rng(1))
    b = [user.key(v, t) for t, v in enumerate(views)]
    assert a != b
    changes = [t for t in range(1, len(b)) if b[t] != b[t - 1]]
    assert changes and all(a[t - 2] == b[t] for t in changes if t >= 2)


def test_user_model_rejects_bad_settings():
    with pytest.raises(ValueError, match="miss_prob"):
        UserModel(miss_prob=1.5)
    with pytest.raises(ValueError, match="late_frames"):
        UserModel(late_frames=(0, 2))
    with pytest.raises(ValueError, match="view_rays"):
        UserModel(view_rays=200)


# ---------------------------------------------------------------- the world's new hooks


def test_observe_layout_matches_the_env_and_draws_nothing():
    layout = sim_layout(8)
    env = MicrobotEnv("nominal", layout=layout)
    obs, _ = env.reset(seed=5)
    model = SensorModel(layout, env.worlds.arena)
    state = env.np_random.bit_generator.state
    for _ in range(20):
        assert np.allclose(env.worlds.observe_layout(model), obs, atol=1e-6)
        assert env.np_random.bit_generator.state == state
        obs, _, term, _, _ = env.step(1)
        state = env.np_random.bit_generator.state
        if term:
            break
    noisy = MicrobotEnv("field", layout=layout)
    noisy.reset(seed=0)
    with pytest.raises(ValueError, match="noisy"):
        noisy.worlds.observe_layout(model)


def test_hold_chaser_phase_outlasts_the_phase_timer():
    env = MicrobotEnv("nominal", physics="kinematic", terminate_on_collision=False,
                      max_steps=1000)  # fmt: skip
    env.reset(seed=2)
    env.worlds.hold_chaser_phase([0], WALK, 300)  # walk phases last at most 75 steps
    modes = []
    for _ in range(300):
        env.step(0)
        modes.append(int(env.chaser_modes[0]))
    assert set(modes) == {WALK}
    env.worlds.hold_chaser_phase([0], CHASE, 100)
    assert env.worlds.chaser_pause[0, 0] == 0
    for _ in range(100):
        env.step(0)
        assert env.chaser_modes[0] == CHASE
    with pytest.raises(ValueError, match="mode"):
        env.worlds.hold_chaser_phase([0], 7, 10)
    with pytest.raises(ValueError, match="steps"):
        env.worlds.hold_chaser_phase([0], WALK, -1)


# ---------------------------------------------------------------- the files


def test_same_seed_byte_identical_files_other_seed_differs(tmp_path):
    a = ensure_dataset(tmp_path / "a", [8, 32], seed=SEED, minutes=1.0)
    b = ensure_dataset(tmp_path / "b", [32, 8], seed=SEED, minutes=1.0)
    c = ensure_dataset(tmp_path / "c", [8], seed=SEED + 1, minutes=1.0)
    assert sorted(a) == [8, 32]
    for s in (8, 32):
        assert a[s].read_bytes() == b[s].read_bytes()
    assert a[8].read_bytes() != c[8].read_bytes()


def test_files_load_for_training_and_a_wrong_sensor_count_is_a_clear_error(tmp_path):
    paths = ensure_dataset(tmp_path, [8, 108], seed=SEED, minutes=1.0)
    for s, path in paths.items():
        data = load_imitation([path], width=s)
        assert data.obs.shape == (300, s) and data.obs.dtype == np.float32
        assert 0.0 <= data.obs.min() and data.obs.max() <= 1.0
    first = load_imitation([paths[8]])
    assert np.array_equal(first.actions, load_imitation([paths[108]]).actions)
    with pytest.raises(DataError, match="8 sensors, expected 108"):
        load_imitation([paths[8]], width=108)
    meta = _meta(paths[108])
    assert meta["sensors"] == 108 and len(meta["layout"]["sensors"]) == 108


def test_navhd_train_refuses_a_file_of_another_sensor_count(tmp_path):
    paths = ensure_dataset(tmp_path, [8], seed=SEED, minutes=1.0)
    proc = subprocess.run(
        [sys.executable, "-m", "navhd_bringup", "train", "--algo", "imitation", "--model",
         "navhd", "--data", str(paths[8]), "--sensors", "16", "--out", str(tmp_path / "run"),
         "--no-progress"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "observations have 8 sensors, expected 16" in proc.stderr
    assert not (tmp_path / "run" / "model.pt").exists()


def test_valid_files_are_reused_stale_ones_regenerated(tmp_path):
    paths = ensure_dataset(tmp_path, [8, 16], seed=SEED, minutes=1.0)
    stamp = {s: p.stat().st_mtime_ns for s, p in paths.items()}
    original = paths[16].read_bytes()
    again = ensure_dataset(tmp_path, [8, 16], seed=SEED, minutes=1.0)
    assert {s: p.stat().st_mtime_ns for s, p in again.items()} == stamp
    # A damaged file is rewritten, identical to the first; its valid neighbour is left alone.
    paths[16].write_bytes(original[:100])
    ensure_dataset(tmp_path, [8, 16], seed=SEED, minutes=1.0)
    assert paths[16].read_bytes() == original
    assert paths[8].stat().st_mtime_ns == stamp[8]
    # Other settings (the user's imperfections, the session's length) mean other files.
    hash_before = _meta(paths[8])["settings_hash"]
    ensure_dataset(tmp_path, [8], seed=SEED, minutes=1.0, user=UserModel(miss_prob=0.2))
    assert _meta(paths[8])["settings_hash"] != hash_before
    ensure_dataset(tmp_path, [8], seed=SEED, minutes=1.5)
    assert load_imitation([paths[8]]).obs.shape == (450, 8)
    assert dataset_path(tmp_path, 8, SEED) == paths[8]


def test_bad_arguments_are_refused_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="1..128"):
        ensure_dataset(tmp_path, [8, 216], seed=0)
    with pytest.raises(ValueError, match="seed"):
        ensure_dataset(tmp_path, [8], seed=-1)
    with pytest.raises(ValueError, match="minutes"):
        ensure_dataset(tmp_path, [8], seed=0, minutes=0.0)
    with pytest.raises(ValueError, match="sensor count"):
        ensure_dataset(tmp_path, [], seed=0)
    assert not list(tmp_path.iterdir())


def test_generator_version_is_part_of_the_hash(monkeypatch):
    layout = sim_layout(8)
    before = userplay.settings_hash(userplay.session_settings(0, 1.0, UserModel()), layout)
    monkeypatch.setattr(userplay, "GENERATOR_VERSION", userplay.GENERATOR_VERSION + 1)
    after = userplay.settings_hash(userplay.session_settings(0, 1.0, UserModel()), layout)
    assert before != after
