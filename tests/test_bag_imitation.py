"""A bag recorded from a running sim trains a model: `navhd record` then `navhd train --data`.

`navhd record` runs as its own process (it starts the sim, demonstrator and recorder nodes);
`navhd train` runs in this process through the CLI's entry point (navhd_bringup.cli.main), which
spares a fresh interpreter's torch import.
"""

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
def test_recorded_demonstrations_train_an_imitation_model(tmp_path, storage, capsys):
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

    import torch
    from navhd_bringup.cli import main

    run = tmp_path / f"imitation_{storage}"
    threads = torch.get_num_threads()
    capsys.readouterr()
    try:
        status = main(["train", "--algo", "imitation", "--model", "navhd", "--data", str(bag),
                       "--out", str(run), "--seed", "0", "--eval-episodes", "4", "--no-progress"])
    finally:
        torch.set_num_threads(threads)  # `navhd train` sets one thread, meant for its process
    out, err = capsys.readouterr()
    assert status == 0, f"navhd train failed:\n{out}\n{err}"
    result = json.loads(out.strip().splitlines()[-1])
    majority = max(actions.tolist().count(a) for a in range(4)) / len(actions)
    assert result["test_acc"] > max(0.25, majority) + 0.05, (result, majority)
    assert (run / "model.pt").exists()
