"""`navhd train` / `navhd eval` end to end, including kill -9 and --resume.

The commands run in this process through the CLI's entry point (navhd_bringup.cli.main, what
`python -m navhd_bringup` calls), which spares each one the seconds a fresh interpreter spends
importing torch; the run that is killed with SIGKILL is a real `python -m navhd_bringup train`
process. They train on the tests' toy env (spec toy_env:make_vector) so they take seconds; the
simulator's own CI-sized run is in test_train_sim.py.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from toy_env import demonstrator, make_vector

from navhd.checkpoint import load_checkpoint
from navhd.learn.data import ImitationData
from navhd.learn.files import save_npz
from navhd.learn.rollouts import collect_demonstrations

TEST_DIR = Path(__file__).resolve().parents[2] / "src" / "test"  # toy_env.py
TOY = "toy_env:make_vector"


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TEST_DIR), env.get("PYTHONPATH", "")])
    env["OMP_NUM_THREADS"] = "1"
    return env


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


DQN_ARGS = [
    "--env",
    TOY,
    "--set",
    "eps_decay=0.99",
    "--set",
    "learning_starts=500",
    "--set",
    "num_envs=4",
    "--no-progress",
]


def test_train_writes_config_metrics_checkpoint_and_events(tmp_path: Path, navhd) -> None:
    out = tmp_path / "run"
    navhd(
        "train",
        "--algo",
        "dqn",
        "--model",
        "navhd",
        "--episodes",
        "450",
        "--seed",
        "1",
        "--out",
        str(out),
        "--eval-every",
        "150",
        "--set",
        "n=128",
        *DQN_ARGS,
    )
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["seed"] == 1 and cfg["model"] == "navhd" and cfg["trainer"]["gamma"] == 0.99
    assert cfg["trainer"]["eps_decay"] == 0.99 and cfg["model_hyper_full"]["n"] == 128
    table = rows(out / "metrics.csv")
    episodes = [int(r["episode"]) for r in table]
    # evaluations fall due every 150 episodes; several envs can finish in the same step
    assert len(episodes) == 4 and episodes[0] == 0 and episodes[-1] >= 450
    assert all(150 * i <= e < 150 * i + 4 for i, e in enumerate(episodes))
    assert {
        "episode",
        "env_steps",
        "wall_s",
        "eval_reward_mean",
        "eval_reward_std",
        "eval_distance_mean",
        "epsilon",
    } <= set(table[0])
    assert float(table[-1]["eval_reward_mean"]) > float(table[0]["eval_reward_mean"])
    assert list((out / "tb").glob("events.out.tfevents.*"))
    ckpt = load_checkpoint(out / "model.pt")
    assert ckpt.model_name == "navhd" and ckpt.hyper["n"] == 128
    assert ckpt.trainer_state["dqn"]["episodes"] == episodes[-1]

    result = navhd(
        "eval", "--model", str(out / "model.pt"), "--episodes", "6", "--seed", "2", "--env", TOY
    )
    stats = json.loads(result.stdout)
    assert stats["episodes"] == 6
    keys = {"reward_mean", "reward_std", "distance_mean", "distance_std", "collisions"}
    assert keys <= set(stats)


def test_kill_9_then_resume_continues_the_same_metrics(tmp_path: Path, navhd) -> None:
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "navhd_bringup",
        "train",
        "--algo",
        "dqn",
        "--model",
        "navhd",
        "--episodes",
        "900",
        "--seed",
        "0",
        "--out",
        str(out),
        "--eval-every",
        "100",
        *DQN_ARGS,
    ]
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 90
    try:
        while time.monotonic() < deadline:
            if (out / "metrics.csv").exists() and len(rows(out / "metrics.csv")) >= 4:
                break
            if proc.poll() is not None:
                pytest.fail(f"training ended before it could be killed: {proc.stderr.read()}")
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    before = rows(out / "metrics.csv")
    saved = load_checkpoint(out / "model.pt").trainer_state["dqn"]["episodes"]
    assert 0 < saved < 900, "the kill must land mid-run"

    navhd("train", "--resume", str(out), "--no-progress")
    after = rows(out / "metrics.csv")
    episodes = [int(r["episode"]) for r in after]
    assert episodes == sorted(set(episodes)), "no row twice, none out of order"
    assert episodes[-1] >= 900
    kept = [r for r in before if int(r["episode"]) <= saved]
    assert after[: len(kept)] == kept, "rows up to the checkpoint are kept as they were"
    assert int(after[len(kept)]["episode"]) > saved
    steps = [int(r["env_steps"]) for r in after]
    assert steps == sorted(steps), "env_steps go on counting from the checkpoint"
    assert yaml.safe_load((out / "config.yaml").read_text())["resumes"] == 1
    assert load_checkpoint(out / "model.pt").trainer_state["dqn"]["episodes"] >= 900


def test_resume_refuses_a_corrupt_checkpoint(tmp_path: Path, navhd) -> None:
    out = tmp_path / "run"
    navhd(
        "train",
        "--algo",
        "dqn",
        "--model",
        "navhd",
        "--episodes",
        "100",
        "--out",
        str(out),
        "--eval-every",
        "100",
        *DQN_ARGS,
    )
    data = bytearray((out / "model.pt").read_bytes())
    data[-100] ^= 0x55
    (out / "model.pt").write_bytes(bytes(data))
    result = navhd("train", "--resume", str(out), "--no-progress", check=False)
    assert result.returncode == 2 and "checksum mismatch" in result.stderr
    assert len(rows(out / "metrics.csv")) == 2  # nothing lost


def test_bad_overrides_are_refused(tmp_path: Path, navhd) -> None:
    result = navhd(
        "train", "--out", str(tmp_path / "r"), "--set", "sigmaa=2", *DQN_ARGS, check=False
    )
    assert result.returncode == 2 and "sigmaa" in result.stderr
    result = navhd("train", "--out", str(tmp_path / "r"), "--set", "lr", *DQN_ARGS, check=False)
    assert result.returncode != 0 and "KEY=VALUE" in result.stderr


def test_imitation_from_npz_and_from_the_live_demonstrator(tmp_path: Path, navhd) -> None:
    demo = demonstrator()
    data = collect_demonstrations(make_vector(4, 0), demo, episodes=40, seed=0)
    save_npz(tmp_path / "demo.npz", ImitationData(data.obs, data.actions))
    for name, source in (
        ("npz", ["--data", str(tmp_path / "demo.npz")]),
        ("live", ["--episodes", "40"]),
    ):
        out = tmp_path / name
        result = navhd(
            "train",
            "--algo",
            "imitation",
            "--model",
            "navhd",
            "--out",
            str(out),
            "--env",
            TOY,
            "--set",
            "max_epochs=30",
            "--set",
            "patience=5",
            "--set",
            "lr=3e-3",
            "--no-progress",
            *source,
        )
        summary = json.loads(result.stdout.strip().splitlines()[-1])
        assert summary["test_acc"] > 0.8, summary
        assert np.array(summary["confusion"]).shape == (4, 4)
        assert summary["eval"]["reward_mean"] > -50.0  # random actions score about -98
        table = rows(out / "metrics.csv")
        assert table[-1]["test_acc"] and table[0]["val_loss"]
        assert load_checkpoint(out / "model.pt").model_name == "navhd"


def test_dqn_replay_prefilled_from_an_npz_of_transitions(tmp_path: Path, navhd) -> None:
    from navhd.learn.data import TransitionArrays

    rng = np.random.default_rng(0)
    n = 600
    batch = TransitionArrays(
        rng.random((n, 8), dtype=np.float32),
        rng.integers(0, 4, n),
        rng.random(n, dtype=np.float32),
        rng.random((n, 8), dtype=np.float32),
        np.zeros(n, bool),
        np.zeros(n, bool),
    )
    np.savez(tmp_path / "t.npz", **batch._asdict())
    out = tmp_path / "run"
    navhd(
        "train",
        "--algo",
        "dqn",
        "--episodes",
        "20",
        "--out",
        str(out),
        "--eval-every",
        "20",
        "--data",
        str(tmp_path / "t.npz"),
        *DQN_ARGS,
    )
    state = load_checkpoint(out / "model.pt").trainer_state["dqn"]
    assert state["replay"]["size"] >= n and state["updates"] > 0  # learning starts at once
    bad = dict(batch._asdict(), obs=np.full((n, 8), np.nan, np.float32))
    np.savez(tmp_path / "bad.npz", **bad)
    result = navhd(
        "train",
        "--algo",
        "dqn",
        "--episodes",
        "20",
        "--out",
        str(tmp_path / "b"),
        "--data",
        str(tmp_path / "bad.npz"),
        *DQN_ARGS,
        check=False,
    )
    assert result.returncode == 2 and "NaN" in result.stderr
