"""The smoke of fig4a, fig4b and fig5a end to end through `navhd experiment --smoke`: real
simulator, real training, the firmware in the loop and the user-play dataset when their modules
are there. Checks every CSV's header and row count against the spec's expansion. The grid is
conftest.py's `smoke_results`, run once with the other specs'."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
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
    return smoke_results  # conftest.py: one grid of every spec, shared with _rest.py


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
