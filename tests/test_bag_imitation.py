"""A bag recorded from a running sim trains a model: `navhd record` then `navhd train --data`."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def navhd(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    out = subprocess.run(
        [sys.executable, "-m", "navhd_bringup", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert out.returncode == 0, f"navhd {' '.join(args)} failed:\n{out.stdout}\n{out.stderr}"
    return out


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_recorded_demonstrations_train_an_imitation_model(tmp_path, storage):
    from navhd.bags import read_imitation

    bag = tmp_path / f"demo_{storage}"
    navhd(
        "record",
        "--source",
        "demonstrator",
        "--out",
        str(bag),
        "--storage",
        storage,
        "--duration",
        "15",
        "--time-scale",
        "8",
        "--namespace",
        "/navhd_test",
    )
    obs, actions, stats = read_imitation([bag])
    assert len(obs) >= 200, stats
    assert obs.shape[1] == 8 and set(actions.tolist()) >= {1, 2, 3}

    run = tmp_path / f"imitation_{storage}"
    out = navhd(
        "train",
        "--algo",
        "imitation",
        "--model",
        "navhd",
        "--data",
        str(bag),
        "--out",
        str(run),
        "--seed",
        "0",
        "--eval-episodes",
        "4",
        "--no-progress",
    )
    result = json.loads(out.stdout.strip().splitlines()[-1])
    majority = max(actions.tolist().count(a) for a in range(4)) / len(actions)
    assert result["test_acc"] > max(0.25, majority) + 0.05, (result, majority)
    assert (run / "model.pt").exists()
