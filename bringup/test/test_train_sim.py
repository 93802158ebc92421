"""The CI-sized run on the real simulator: `navhd train --algo dqn --model navhd` must beat the
untrained policy it starts from.

Sizing (one core, about 30-40 s): 500 training episodes (8 envs, about 70k env steps, 8k
updates), epsilon decaying 0.99 per episode so the run is mostly greedy after ~230 episodes
(Table III's 0.999 is sized for the paper's 10000 episodes). The untrained policy and the trained
one are evaluated on the same 50 start states (eval seed fixed), and the gain must be three
standard errors clear (Welch's t from the logged means and stds). Both commands run in this
process (conftest.py's navhd_cli): their subject is the learning, not the process.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable
from pathlib import Path

import pytest

pytest.importorskip("navhd_sim")

EVAL_EPISODES = 50


@pytest.mark.slow
def test_dqn_navhd_improves_over_the_untrained_policy(
    tmp_path: Path, navhd_cli: Callable[..., str]
) -> None:
    out = tmp_path / "run"
    navhd_cli(
        "train",
        "--algo",
        "dqn",
        "--model",
        "navhd",
        "--episodes",
        "500",
        "--seed",
        "0",
        "--out",
        str(out),
        "--eval-every",
        "250",
        "--eval-episodes",
        str(EVAL_EPISODES),
        "--set",
        "eps_decay=0.99",
        "--no-progress",
    )
    with (out / "metrics.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    first, last = rows[0], rows[-1]
    assert int(first["episode"]) == 0 and int(last["episode"]) >= 500
    m0, s0 = float(first["eval_reward_mean"]), float(first["eval_reward_std"])
    m1, s1 = float(last["eval_reward_mean"]), float(last["eval_reward_std"])
    t = (m1 - m0) / math.sqrt((s0**2 + s1**2) / EVAL_EPISODES)
    print(f"untrained {m0:.1f} +- {s0:.1f}, trained {m1:.1f} +- {s1:.1f}, t = {t:.1f}")
    assert m1 - m0 > 20.0 and t > 3.0, rows


@pytest.mark.slow
def test_imitation_of_the_sim_demonstrator(
    tmp_path: Path, navhd_cli: Callable[..., str]
) -> None:
    out = tmp_path / "imitation"
    stdout = navhd_cli(
        "train",
        "--algo",
        "imitation",
        "--model",
        "navhd",
        "--episodes",
        "16",
        "--seed",
        "0",
        "--out",
        str(out),
        "--set",
        "max_epochs=40",
        "--no-progress",
    )
    summary = json.loads(stdout.strip().splitlines()[-1])
    print(summary)
    assert summary["test_acc"] > 0.7  # four actions; the demonstrator mostly drives forward
    # random actions score about -70 here: the imitator drives for hundreds of steps
    assert summary["eval"]["reward_mean"] > 0.0
