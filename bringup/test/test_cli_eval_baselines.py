"""`navhd eval --policy random|demonstrator`: baselines measured in the same episodes."""
import json
import subprocess
import sys


def navhd_eval(*args):
    out = subprocess.run([sys.executable, "-m", "navhd_bringup", "eval", *args],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_demonstrator_outlasts_random_in_the_same_episodes():
    random = navhd_eval("--policy", "random", "--episodes", "8", "--seed", "5")
    demo = navhd_eval("--policy", "demonstrator", "--episodes", "8", "--seed", "5")
    assert random["episodes"] == demo["episodes"] == 8
    assert demo["length_mean"] > 2 * random["length_mean"], (demo, random)
    again = navhd_eval("--policy", "random", "--episodes", "8", "--seed", "5")
    timing = ("wall_s", "wall_ms_per_step")  # how long it took: the one thing a seed does not fix
    assert {k: v for k, v in again.items() if k not in timing} == {
        k: v for k, v in random.items() if k not in timing}


def test_model_and_policy_are_exclusive():
    out = subprocess.run([sys.executable, "-m", "navhd_bringup", "eval", "--policy", "random",
                          "--model", "x.pt"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "not allowed with" in out.stderr
