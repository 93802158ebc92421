"""The command line's tests train on the navhd package's toy env (src/test/toy_env.py, an env
spec "toy_env:make_vector") so they take seconds; torch stays on one thread. The experiment
smoke tests share one grid (`smoke_results`); tests whose subject is a command, not its process,
run it in this process (`navhd_cli`)."""
from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import torch

TOY_DIR = Path(__file__).resolve().parents[2] / "src" / "test"
if str(TOY_DIR) not in sys.path:
    sys.path.insert(0, str(TOY_DIR))

torch.set_num_threads(1)


SMOKE_SPECS = ["fig4a", "fig4b", "fig5a", "fig4c", "fig4d", "fig5b", "table4"]
"""Every paper spec: test_experiment_smoke.py checks the first three, _rest.py the others."""


@pytest.fixture(scope="session")
def smoke_results(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One `navhd experiment --smoke` of every paper spec, two units at a time, shared by the
    smoke tests (a unit's cost is its process's start, so one grid beats two)."""
    results = tmp_path_factory.mktemp("smoke") / "results-smoke"
    proc = subprocess.run(
        [sys.executable, "-m", "navhd_bringup", "experiment", *SMOKE_SPECS, "--smoke",
         "--results-dir", str(results), "--jobs", "2"],
        capture_output=True, text=True, timeout=1500,
        env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr[-4000:]
    return results


@pytest.fixture
def navhd_cli() -> Callable[..., str]:
    """`navhd ARGS` in this process (no interpreter start, no torch import): asserts that it
    exits 0 and returns what it printed on stdout."""
    from navhd_bringup.cli import main

    def run(*args: str) -> str:
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            status = main(list(args))
        assert status == 0, (args, status, out.getvalue()[-2000:])
        return out.getvalue()

    return run
