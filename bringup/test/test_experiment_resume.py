"""`navhd experiment` through the CLI on the real simulator: a capped pass, a full pass killed
mid-run (SIGKILL to the whole process group), the rerun that resumes and completes it without a
duplicated row, and a last rerun that finds nothing to do."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from navhd_bringup.experiments import schema
from navhd_bringup.experiments.runs import last_episode, read_rows

pytestmark = pytest.mark.slow

EPISODES = 300
SPEC = {
    "name": "resume", "title": "kill and resume", "figure": "none",
    "stages": [
        {"kind": "dqn", "models": ["navhd"], "seeds": [3], "episodes": EPISODES,
         "eval_every": 10, "eval_episodes": 2, "set": {"learning_starts": 200}},
        {"kind": "test", "name": "nominal", "episodes": 2, "profile": "nominal",
         "policy": "float"},
    ],
}


def experiment(spec: Path, results: Path, *extra: str, **popen) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "navhd_bringup", "experiment", str(spec), "--results-dir",
         str(results), "--log-every", "1", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, **popen)


def finish(proc: subprocess.Popen, timeout: float = 400) -> str:
    _, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err[-3000:]
    return err


def wait_for(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def group_gone(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


def test_kill_resume_extend_without_duplicates(tmp_path: Path) -> None:
    spec = tmp_path / "resume.yaml"
    spec.write_text(yaml.safe_dump(SPEC))
    results = tmp_path / "results"
    run_dir = results / "resume" / "runs" / "navhd-s3"
    metrics = run_dir / "metrics.csv"

    # 1. a capped pass: the run stops at 30 episodes and is "partial" for the spec
    err = finish(experiment(spec, results, "--episodes", "30"))
    assert "\r" not in err and "episodes (" in err  # plain progress lines, not a redrawn bar
    assert 30 <= last_episode(metrics) < EPISODES
    runs = read_rows(results / "resume" / schema.RUNS, schema.RUNS_COLUMNS)
    assert {r["stage"]: r["status"] for r in runs} == {"dqn": "partial", "nominal": "done"}

    # 2. the full pass, killed with its whole group while the run is between checkpoints
    proc = experiment(spec, results, start_new_session=True)
    wait_for(lambda: (last_episode(metrics) or 0) >= 60, 300, "the extended run to pass 60")
    assert last_episode(metrics) < EPISODES
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate()
    wait_for(lambda: group_gone(proc.pid), 30, "the runner and its children to die")
    killed_at = last_episode(metrics)

    # 3. the rerun resumes it from its checkpoint and completes the grid
    err = finish(experiment(spec, results))
    assert "resume" in err
    rows = read_rows(metrics)
    episodes = [int(r["episode"]) for r in rows]
    assert episodes == sorted(set(episodes)), "duplicated or reordered metrics rows"
    assert episodes[-1] >= EPISODES > killed_at
    curves = read_rows(results / "resume" / schema.CURVES, schema.CURVES_COLUMNS)
    assert [int(r["episode"]) for r in curves] == episodes
    tests = read_rows(results / "resume" / schema.EPISODES, schema.EPISODES_COLUMNS)
    assert len(tests) == 2 and {r["train_episodes"] for r in tests} == {str(episodes[-1])}
    assert {r["eval_seed"] for r in tests} == {str(schema.TEST_SEED_BASE + 3)}
    runs = {r["stage"]: r for r in read_rows(results / "resume" / schema.RUNS)}
    assert runs["dqn"]["status"] == "done" and runs["nominal"]["status"] == "done"
    assert "--resume" in runs["dqn"]["command"] and "--episodes 30" in runs["dqn"]["command"]
    assert yaml.safe_load((run_dir / "config.yaml").read_text())["resumes"] >= 2

    # 4. nothing left to do: no process started, no file changed
    before = {p: p.read_bytes() for p in (metrics, results / "resume" / schema.EPISODES)}
    err = finish(experiment(spec, results), timeout=120)
    assert ": train" not in err and ": resume" not in err and ": test" not in err
    assert {p: p.read_bytes() for p in before} == before
