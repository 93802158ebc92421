"""`navhd render`: the one command line that draws an episode (the simulator has none)."""

import json

from navhd_bringup.cli import main


def test_render_a_named_policy_writes_gif_png_and_a_json_summary(tmp_path, capsys):
    assert main(["render", "--policy", "random", "--seed", "2", "--out", str(tmp_path)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["policy"] == "random" and summary["seed"] == 2
    assert (tmp_path / "episode.gif").stat().st_size > 0
    assert (tmp_path / "episode.png").stat().st_size > 0


def test_render_refuses_an_unknown_profile_with_a_clear_error(tmp_path, capsys):
    rc = main(["render", "--policy", "demonstrator", "--profile", "moon", "--out", str(tmp_path)])
    assert rc == 2 and "navhd render:" in capsys.readouterr().err
