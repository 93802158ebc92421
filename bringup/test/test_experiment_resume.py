"""`navhd experiment` through the CLI on the real simulator: a capped pass, a full pass killed
mid-run (SIGKILL to the whole process group: the runner, its zygote and the training unit), the
rerun that resumes and completes it without a duplicated row, and a last rerun that finds
nothing to do. The full pass is stopped (SIGSTOP) before it is checked and killed, so "mid-run"
holds however fast the machine trains."""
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
from navhd_bringup.experiments.zygote import UNIT_ENV, Zygote, ZygoteChild

pytestmark = pytest.mark.slow

EPISODES = 150  # the kill comes at 60: 90 episodes of margin, then stopped and checked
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


def descendants(pid: int) -> dict[int, int]:
    """Every process below `pid` (children, theirs, ...) -> its process group, from /proc."""
    table = {}
    for entry in Path("/proc").iterdir():
        try:
            stat = (entry / "stat").read_text() if entry.name.isdigit() else ""
        except OSError:  # gone meanwhile
            continue
        if not stat:
            continue
        ppid, pgid = (int(f) for f in stat.rsplit(")", 1)[1].split()[1:3])
        table[int(entry.name)] = (ppid, pgid)
    found, todo = {}, [pid]
    while todo:
        parent = todo.pop()
        for child, (ppid, pgid) in table.items():
            if ppid == parent and child not in found:
                found[child] = pgid
                todo.append(child)
    return found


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
    os.killpg(proc.pid, signal.SIGSTOP)  # nothing moves between this check and the kill
    try:
        stopped_at = last_episode(metrics)
        tree = descendants(proc.pid)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
    assert stopped_at < EPISODES
    # every process below the runner (its zygote, the training unit forked from it) was in
    # the group the kill reached
    assert tree and all(pgid == proc.pid for pgid in tree.values()), tree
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


PROBE = """
import os, signal, sys
print(os.environ.get("NAVHD_ZYGOTE_TEST"), sys.argv[1:], repr(sys.stdin.read()), os.getcwd())
print("on stderr", file=sys.stderr)
if sys.argv[1] == "raise":
    raise RuntimeError("boom")
if sys.argv[1] == "pause":
    signal.pause()
sys.exit(int(sys.argv[1]))
"""


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def test_zygote_units_keep_the_process_contract(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """Units forked from a zygote: exit statuses, output, stdin, environment and working
    directory as `python -m` gives them, a zygote of one thread with torch loaded (fork-safe),
    and a unit that dies when the zygote does. Torch alone is preloaded (the rest of PRELOAD
    costs time, not threads); the smoke grids run the runner's own zygote."""
    (tmp_path / "zygote_probe.py").write_text(PROBE)
    monkeypatch.syspath_prepend(str(tmp_path))  # units get the runner's sys.path
    monkeypatch.chdir(tmp_path)
    zygote = Zygote(preload=["torch", "navhd_bringup.experiments.zygote"])
    env = {**os.environ, **UNIT_ENV, "NAVHD_ZYGOTE_TEST": "seen"}

    def start(arg: str, log: str) -> ZygoteChild:
        child = zygote.start(["-m", "zygote_probe", arg], tmp_path / log, env)
        assert child is not None, zygote.broken
        return child

    try:
        codes = {arg: start(arg, f"{arg}.log") for arg in ("0", "3", "raise")}
        assert zygote.pid is not None
        status = Path(f"/proc/{zygote.pid}/status").read_text()
        assert status.split("Threads:")[1].split()[0] == "1"
        assert {arg: child.wait(120) for arg, child in codes.items()} == {
            "0": 0, "3": 3, "raise": 1}
        log = (tmp_path / "3.log").read_text()
        assert f"seen ['3'] '' {tmp_path}\non stderr\n" == log
        assert "RuntimeError: boom" in (tmp_path / "raise.log").read_text()
        paused = start("pause", "paused.log")
        paused.terminate()
        assert paused.wait(120) == -signal.SIGTERM
        orphan = start("pause", "orphan.log")
        orphan_log = tmp_path / "orphan.log"
        wait_for(lambda: orphan_log.exists() and "on stderr" in orphan_log.read_text(), 120,
                 "the orphan-to-be to start")
    finally:
        zygote.stop()
    wait_for(lambda: not alive(orphan.pid), 30, "the unit to die with its zygote")
