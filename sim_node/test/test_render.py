"""The episode renderer (GIF + PNG) and draw_trajectory."""

import numpy as np
import pytest
from navhd_sim import get_profile
from navhd_sim.episodes import render_episode
from navhd_sim.render import draw_trajectory
from PIL import Image

from navhd.layout import default_layout


def test_render_episode_writes_a_gif_and_a_png(tmp_path):
    summary = render_episode("demonstrator", tmp_path / "e.gif", tmp_path / "e.png", seed=1,
                             max_steps=15)  # fmt: skip
    with Image.open(tmp_path / "e.gif") as gif:
        assert gif.n_frames == summary["frames"] == summary["steps"] + 1
    with Image.open(tmp_path / "e.png") as png:
        assert png.size[0] > 200 and png.size[1] > 200
        # Not blank: the path, the robot and the cones put many colours in it.
        assert len(np.unique(np.asarray(png.convert("RGB")).reshape(-1, 3), axis=0)) > 20
    assert summary["steps"] <= 15 and "distance_m" in summary


def test_draw_trajectory_rejects_bad_poses(tmp_path):
    cfg, layout = get_profile("nominal"), default_layout()
    with pytest.raises(ValueError):
        draw_trajectory(np.zeros((0, 3)), layout, cfg, tmp_path / "x.png")
    with pytest.raises(ValueError):
        draw_trajectory(np.array([[0.0, np.nan, 0.0]]), layout, cfg, tmp_path / "x.png")
    out = draw_trajectory(np.array([[1.0, 1.0, 0.0], [1.1, 1.0, 0.1]]), layout, cfg,
                          tmp_path / "t.png", chasers=np.array([[2.0, 2.0]]))  # fmt: skip
    assert out.exists()


def test_human_render_mode_draws_through_pygame(monkeypatch):
    pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # no display here; pygame's own null driver
    from navhd_sim import MicrobotEnv

    env = MicrobotEnv(render_mode="human", control_rate=50.0)
    env.reset(seed=0)
    env.step(1)
    assert env._window is not None and env._window.get_size()[0] > 100
    env.close()
    assert env._window is None


def test_what_was_hit_names_the_nearest_wall_pillar_or_chaser():
    from navhd_sim.profiles import get_profile
    from navhd_sim.render import what_was_hit

    cfg = get_profile("nominal")
    pillars = np.array([[1.0, 1.0, 0.1]])
    assert what_was_hit((0.06, 1.5, 0.0), cfg, pillars) == "wall (left)"
    assert what_was_hit((1.0, 1.16, 0.0), cfg, pillars) == "pillar 0"
    chasers = np.array([[2.0, 2.0], [1.5, 0.5]])
    assert what_was_hit((1.5, 0.33, 0.0), cfg, pillars, chasers) == "chaser 1"
