"""The command line's tests train on the navhd package's toy env (src/test/toy_env.py, an env
spec "toy_env:make_vector") so they take seconds; torch stays on one thread. The experiment
smoke tests share one grid (`smoke_results`); tests whose subject is a command, not its process,
run it in this process (`navhd_cli`)."""
from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch

TOY_DIR = Path(__file__).resolve().parents[2] / "src" / "test"
if str(TOY_DIR) not in sys.path:
    sys.path.insert(0, str(TOY_DIR))

torch.set_num_threads(1)


SMOKE_SPECS = ["fig4a", "fig4b", "fig5a", "fig4c", "fig4d", "fig5b", "table4"]
"""Every paper spec, checked by test_experiment_smoke.py."""


@pytest.fixture(scope="session")
def smoke_results(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One `navhd experiment --smoke` of every paper spec, two units at a time, shared by the
    smoke tests (a unit's cost is its process's start, so one grid beats two). At nice 10: its
    two CPU-bound units would otherwise take the CPU from the other pytest worker's real-time
    loops (QEMU and nodes at 10 Hz): a 2026-12-17 fresh-clone run's QEMU bridge tests, in its
    first minutes, timed out beside it (3 s idle, over 40 s there)."""
    results = tmp_path_factory.mktemp("smoke") / "results-smoke"
    proc = subprocess.run(
        ["nice", "-n", "10", sys.executable, "-m", "navhd_bringup", "experiment", *SMOKE_SPECS,
         "--smoke", "--results-dir", str(results), "--jobs", "2"],
        capture_output=True, text=True, timeout=1500,
        env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr[-4000:]
    return results


@dataclass
class CliResult:
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def navhd(capsys: pytest.CaptureFixture[str]) -> Callable[..., CliResult]:
    """`navhd ARGS` in this process (no interpreter start, no torch import): its exit status and
    what it printed; with check (the default) a non-zero status fails the test."""
    from navhd_bringup.cli import main

    def call(*args: str, check: bool = True) -> CliResult:
        capsys.readouterr()  # only this command's output
        try:
            code = main(list(args))
        except SystemExit as exc:  # as the interpreter ends `python -m navhd_bringup`
            if isinstance(exc.code, str):
                print(exc.code, file=sys.stderr)
            code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
        out, err = capsys.readouterr()
        if check and code != 0:
            raise AssertionError(f"navhd {' '.join(args)} failed ({code}):\n{err[-3000:]}")
        return CliResult(int(code or 0), out, err)

    return call


@pytest.fixture
def navhd_cli(navhd: Callable[..., CliResult]) -> Callable[..., str]:
    """`navhd ARGS` in this process, which must exit 0: what it printed on stdout."""
    return lambda *args: navhd(*args).stdout
