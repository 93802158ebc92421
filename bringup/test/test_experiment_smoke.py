"""Every paper spec end to end through `navhd experiment --smoke`, so that `make test` runs each
experiment at a tiny size: real simulator, real training, the firmware in the loop and the
user-play dataset when their modules are there, the real firmware bench, then `navhd report` over
all of it. Checks fig4a, fig4b and fig5a's CSV headers and row counts against the spec's
expansion, and the others' runs and tables. The grid is conftest.py's `smoke_results`; its tests
stay in this one file, so that pytest-xdist (`--dist loadfile`) runs them on one worker and the
grid is built once (in two files it was built by both workers at once, 2026-12-17)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from navhd_bringup.cli import main
from navhd_bringup.experiments import schema
from navhd_bringup.experiments.runs import last_episode, read_rows
from navhd_bringup.experiments.spec import SMOKE_EPISODES, SMOKE_TEST_EPISODES

pytestmark = pytest.mark.slow

MODELS = ["dnn", "navhd", "reacthd"]
HAVE_HIL = importlib.util.find_spec("navhd_bringup.experiments.hil") is not None
HAVE_USERPLAY = importlib.util.find_spec("navhd_bringup.experiments.userplay") is not None


def header(path: Path) -> list[str]:
    return path.read_text().splitlines()[0].split(",")


@pytest.fixture
def smoke(smoke_results: Path) -> Path:
    return smoke_results  # conftest.py: one grid of every spec


def test_fig4a_curves(smoke: Path) -> None:
    exp = smoke / "fig4a"
    assert header(exp / schema.CURVES) == schema.CURVES_COLUMNS
    curves = read_rows(exp / schema.CURVES)
    for model in MODELS:
        metrics = exp / "runs" / f"{model}-s0" / "metrics.csv"
        assert last_episode(metrics) >= SMOKE_EPISODES
        mine = [r for r in curves if r["run"] == f"{model}-s0"]
        assert len(mine) == len(read_rows(metrics)) >= 3  # episode 0, then every 3 episodes
        assert {r["model"] for r in mine} == {model} and {r["profile"] for r in mine} == {
            "nominal"}
    assert len(curves) == sum(len(read_rows(exp / "runs" / f"{m}-s0" / "metrics.csv"))
                              for m in MODELS)
    runs = read_rows(exp / schema.RUNS, schema.RUNS_COLUMNS)
    assert [(r["run"], r["status"]) for r in runs] == [(f"{m}-s0", "done") for m in MODELS]
    assert all(r["command"].startswith("python -m navhd_bringup train --algo dqn")
               for r in runs)


def test_fig4b_test_episodes(smoke: Path) -> None:
    exp = smoke / "fig4b"
    assert header(exp / schema.EPISODES) == schema.EPISODES_COLUMNS
    rows = read_rows(exp / schema.EPISODES)
    count = {}
    for r in rows:
        key = (r["eval_profile"], r["policy"], r["model"])
        count[key] = count.get(key, 0) + 1
    expected = {("field", "float", m): SMOKE_TEST_EPISODES for m in MODELS}
    expected.update({("nominal", "float", m): SMOKE_TEST_EPISODES for m in MODELS})
    if HAVE_HIL:
        expected[("field", "firmware", "navhd")] = SMOKE_TEST_EPISODES
    assert count == expected
    assert {r["eval_seed"] for r in rows} == {str(schema.TEST_SEED_BASE)}
    assert {r["train_profile"] for r in rows} == {"nominal"}
    runs = read_rows(exp / schema.RUNS, schema.RUNS_COLUMNS)
    assert len(runs) == 7
    firmware = [r["status"] for r in runs if r["stage"] == "field-firmware"]
    assert firmware == ["done" if HAVE_HIL else "skipped"]


def test_fig5a_imitation(smoke: Path) -> None:
    exp = smoke / "fig5a"
    if not HAVE_USERPLAY:
        runs = read_rows(exp / schema.RUNS, schema.RUNS_COLUMNS)
        assert {r["status"] for r in runs} == {"skipped"}
        pytest.skip("navhd_bringup.experiments.userplay is not there yet: imitation skipped")
    assert header(exp / schema.IMITATION) == schema.IMITATION_COLUMNS
    rows = read_rows(exp / schema.IMITATION)
    # smoke: the smallest and the largest sensor count, one seed
    assert sorted((r["model"], int(r["sensors"])) for r in rows) == sorted(
        (m, s) for m in MODELS for s in (8, 128))
    for r in rows:
        assert 0.0 <= float(r["test_acc"]) <= 1.0 and int(r["pairs"]) > 0
    runs = read_rows(exp / schema.RUNS, schema.RUNS_COLUMNS)
    assert len(runs) == 7 and {r["status"] for r in runs} == {"done"}


def test_the_other_specs_run_at_smoke_size_and_report(smoke_results: Path,
                                                      tmp_path: Path) -> None:
    results = smoke_results  # conftest.py: one grid of every spec
    for name in ("fig4c", "fig4d", "fig5b"):
        runs = read_rows(results / name / schema.RUNS, schema.RUNS_COLUMNS)
        assert runs and {r["status"] for r in runs} == {"done"}, (name, runs)
        curves = read_rows(results / name / schema.CURVES)
        assert {r["run"] for r in curves} == {r["run"] for r in runs}
    assert {r["model"] for r in read_rows(results / "fig4c" / schema.CURVES)} == {
        "dnn-qual", "reacthd-qual", "ldc", "ldc-bin"}
    assert {r["sensors"] for r in read_rows(results / "fig5b" / schema.CURVES)} == {"8", "108"}
    table = read_rows(results / "table4" / schema.FIRMWARE, schema.FIRMWARE_COLUMNS)
    assert sorted(r["model"] for r in table) == ["dnn", "navhd", "reacthd"]
    # instructions: the mean over seeded inputs (the DNN's depend on them)
    assert all(float(r["instructions"]) > 0 and int(r["flash_bytes"]) > 0 for r in table)

    out = tmp_path / "RESULTS.md"
    assert main(["report", "--results", str(results), "--out", str(out)]) == 0
    text = out.read_text()
    for figure in ("Fig. 4c", "Fig. 4d", "Fig. 5b", "Table IV"):
        assert figure in text
