"""The smoke of the other specs (fig4c, fig4d, fig5b, table4), so that `make test` runs every
experiment at a tiny size (test_experiment_smoke.py has fig4a, fig4b, fig5a): real training,
the real firmware bench, then `navhd report` over all of it. The grid is conftest.py's
`smoke_results`, run once with test_experiment_smoke.py's specs."""
from __future__ import annotations

from pathlib import Path

import pytest
from navhd_bringup.cli import main
from navhd_bringup.experiments import schema
from navhd_bringup.experiments.runs import read_rows

pytestmark = pytest.mark.slow

SPECS = ["fig4c", "fig4d", "fig5b", "table4"]


def test_the_other_specs_run_at_smoke_size_and_report(smoke_results: Path,
                                                      tmp_path: Path) -> None:
    results = smoke_results  # conftest.py: one grid of every spec, SPECS among them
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
