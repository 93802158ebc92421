"""`navhd eval --policy random|demonstrator`: baselines measured in the same episodes (the
command in this process, conftest.py's navhd_cli: its subject is what it prints)."""
import json

import pytest
from navhd_bringup.cli import main


def test_demonstrator_outlasts_random_in_the_same_episodes(navhd_cli):
    def navhd_eval(*args):
        return json.loads(navhd_cli("eval", *args))

    random = navhd_eval("--policy", "random", "--episodes", "8", "--seed", "5")
    demo = navhd_eval("--policy", "demonstrator", "--episodes", "8", "--seed", "5")
    assert random["episodes"] == demo["episodes"] == 8
    assert demo["length_mean"] > 2 * random["length_mean"], (demo, random)
    again = navhd_eval("--policy", "random", "--episodes", "8", "--seed", "5")
    timing = ("wall_s", "wall_ms_per_step")  # how long it took: the one thing a seed does not fix
    assert {k: v for k, v in again.items() if k not in timing} == {
        k: v for k, v in random.items() if k not in timing}


def test_model_and_policy_are_exclusive(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["eval", "--policy", "random", "--model", "x.pt"])
    assert exc.value.code == 2 and "not allowed with" in capsys.readouterr().err
