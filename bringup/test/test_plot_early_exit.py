"""bench/plot_early_exit.py: the committed trade-off plot is what the committed results draw, and
a changed result makes it stale."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "bench" / "plot_early_exit.py"
RESULTS = REPO / "results" / "early-exit"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=120)


def test_the_committed_plot_is_what_the_committed_results_draw():
    done = _run("--check")
    assert done.returncode == 0, done.stderr


def _copy(tmp: Path) -> Path:
    """The plot's inputs only: the bench JSON and the test CSVs."""
    res = tmp / "early-exit"
    shutil.copytree(RESULTS / "tests", res / "tests",
                    ignore=shutil.ignore_patterns("*.json"))
    shutil.copy(RESULTS / "bench_firmware_early_exit.json", res)
    return res


def test_a_changed_test_episode_makes_the_plot_stale(tmp_path):
    res, png = _copy(tmp_path), tmp_path / "plot.png"
    assert _run("--results", str(res), "--out", str(png)).returncode == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert _run("--results", str(res), "--out", str(png), "--check").returncode == 0
    csv = res / "tests" / "field" / "navhd-robust-adv44-s3.csv"
    lines = csv.read_text().splitlines()
    head, first = lines[0].split(","), lines[1].split(",")
    first[head.index("distance")] = "9.9"
    csv.write_text("\n".join([lines[0], ",".join(first), *lines[2:]]) + "\n")
    stale = _run("--results", str(res), "--out", str(png), "--check")
    assert stale.returncode == 1 and "stale" in stale.stderr


def test_a_bench_entry_that_is_not_an_early_exit_run_is_refused(tmp_path):
    res = _copy(tmp_path)
    bench = json.loads((res / "bench_firmware_early_exit.json").read_text())
    first = next(iter(bench["models"].values()))
    bench["models"]["/tmp/et/adv16-s0/model.pt"] = first
    (res / "bench_firmware_early_exit.json").write_text(json.dumps(bench))
    done = _run("--results", str(res), "--out", str(tmp_path / "p.png"))
    assert done.returncode != 0 and "not a prefix-trained run" in done.stderr
