"""Units started from a warm zygote instead of a fresh interpreter.

A unit's `python -m MODULE ARGS` spends most of a small run importing: torch, and torch._dynamo,
which building any torch.optim optimizer imports (`add_param_group` is wrapped by
`torch._compile._disable_dynamo`); 9-14 s a unit on a loaded 2-core machine, for 0.2 s of
smoke training. The zygote is a `multiprocessing` forkserver that imports those once; each
unit is a process forked from it that runs its argv as `python -m` would.

Each unit stays its own process, as with a fresh interpreter: stdin from /dev/null, stdout and
stderr into the unit's log, the environment the runner gives it, its exit status (negative: the
signal that killed it), SIGKILLed when its parent dies. The zygote and its children are in the
runner's process group, so killing the group stops them all; the zygote exits when the runner
does (its "alive" pipe closes, or `stop` kills it), and its children then die with it. What
differs from a fresh interpreter: the modules are those of the zygote's start (an edit during a
grid reaches the next grid, not the next unit); environment variables read when a preloaded
module is imported are UNIT_ENV's and the runner's at that start; `ps` shows the forkserver's
command line; the runner's main module must be safe to import (multiprocessing's rule: the
`if __name__ == "__main__"` idiom; `python -m navhd_bringup` and the `navhd` script are).

Safe with torch because the zygote runs no torch op and starts with OMP_NUM_THREADS=1: no
OpenMP, OpenBLAS or intra-op thread exists when it forks (it has one thread,
test_experiment_resume.py checks). Forking the runner itself would save the zygote's own
imports, but the runner has the caller's environment (numpy's OpenBLAS may have started its
threads) and the runner's state (locks, signal handlers, open logs).
"""
from __future__ import annotations

import atexit
import contextlib
import multiprocessing
import os
import runpy
import signal
import subprocess
import sys
import traceback
from collections.abc import Iterator
from multiprocessing import forkserver
from pathlib import Path
from typing import Any

PRELOAD = [
    "torch", "torch._dynamo", "torch.optim", "torch.utils.tensorboard", "numpy", "yaml",
    "navhd_sim", "navhd.policy", "navhd.learn.dqn", "navhd.learn.evaluate",
    "navhd.learn.imitation", "navhd_bringup.cli", "navhd_bringup.cli.envs",
    "navhd_bringup.cli.evaluate", "navhd_bringup.cli.train", "navhd_bringup.experiments.zygote",
]
"""What every unit would import. Not the modules units run as `__main__` (runpy would warn and
run a second copy): navhd_bringup.__main__, navhd_bringup.experiments.worker."""

_SERVER: Any = forkserver._forkserver
"""multiprocessing's forkserver (Python 3.11): its pid and `_stop` are not public."""

UNIT_ENV = {"OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
"""On top of the runner's environment, for units (and for the zygote, which imports torch)."""


def die_with_parent() -> None:
    """In the child: SIGKILL it when its parent dies, however the parent dies (Linux prctl
    PR_SET_PDEATHSIG), so no orphan trains on into a folder a rerun takes over."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


@contextlib.contextmanager
def _environ(extra: dict[str, str]) -> Iterator[None]:
    saved = {k: os.environ.get(k) for k in extra}
    os.environ.update(extra)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class Zygote:
    """The runner's handle: `start(argv, log, env)` a unit, None where the zygote cannot."""

    def __init__(self, preload: list[str] | None = None) -> None:
        self.ctx = multiprocessing.get_context("forkserver")
        self.preload = PRELOAD if preload is None else preload
        self.broken: str | None = None

    def warm(self) -> None:
        """Start the zygote now: it imports while the runner plans (it accepts units after)."""
        try:
            self._ensure()
        except OSError as exc:
            self.broken = f"{type(exc).__name__}: {exc}"

    def _ensure(self) -> int:
        with _environ(UNIT_ENV):
            self.ctx.set_forkserver_preload(self.preload)
            forkserver.ensure_running()
        return int(_SERVER._forkserver_pid)

    @property
    def pid(self) -> int | None:
        return _SERVER._forkserver_pid

    def stop(self) -> None:
        """Kill the zygote (a unit still running dies with it): a runner that returns early
        must not wait for, or leave behind, a zygote still importing."""
        if _SERVER._forkserver_pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(_SERVER._forkserver_pid, signal.SIGKILL)
            _SERVER._stop()

    def start(self, argv: list[str], log: Path, env: dict[str, str]) -> ZygoteChild | None:
        """A child running `python *argv`, or None: not a `-m MODULE` argv, or the zygote failed
        (a preloaded module that does not import: the unit then runs as a plain process and
        its log shows the error)."""
        if self.broken is not None or argv[:1] != ["-m"] or len(argv) < 2:
            return None
        try:
            process = self.ctx.Process(
                target=unit_main, name=argv[1],
                args=(argv, str(log), env, os.getcwd(), self._ensure()))
            process.daemon = True  # a runner that dies of an exception terminates it at exit
            process.start()
        except (OSError, EOFError) as exc:
            self.broken = f"{type(exc).__name__}: {exc}"
            return None
        return ZygoteChild(process)


class ZygoteChild:
    """A zygote child with the part of subprocess.Popen's interface the runner uses."""

    def __init__(self, process: Any) -> None:
        self._process = process
        self.pid: int = process.pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None and self._process.exitcode is not None:
            self.returncode = int(self._process.exitcode)
            self._process.close()
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is None:
            self._process.join(timeout)
        code = self.poll()
        if code is None:
            raise subprocess.TimeoutExpired(self._process.name, timeout or 0.0)
        return code

    def terminate(self) -> None:
        if self.poll() is None:
            self._process.terminate()

    def kill(self) -> None:
        if self.poll() is None:
            self._process.kill()


def unit_main(argv: list[str], log: str, env: dict[str, str], cwd: str, zygote_pid: int) -> None:
    """In the forked child: what `python *argv` would do, then exit with its status."""
    die_with_parent()
    if os.getppid() != zygote_pid:  # the zygote died before prctl took hold
        os._exit(1)
    stdin = os.open(os.devnull, os.O_RDONLY)
    out = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    sys.stdout.flush()
    sys.stderr.flush()
    for fd, target in ((stdin, 0), (out, 1), (out, 2)):
        os.dup2(fd, target)
    os.close(stdin)
    os.close(out)
    os.environ.clear()
    os.environ.update(env)
    os.chdir(cwd)
    multiprocessing.current_process().daemon = False  # the unit may start processes
    multiprocessing.set_start_method(None, force=True)  # with the default method, as in python
    code = _run_module(argv[1], argv[2:])
    atexit._run_exitfuncs()  # os._exit (the forkserver's) would skip them
    sys.stdout.flush()
    sys.stderr.flush()
    sys.exit(code)


def _run_module(module: str, args: list[str]) -> int:
    sys.argv = [module, *args]  # runpy puts the module's path first, as `python -m` does
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit as exc:
        if exc.code is None or isinstance(exc.code, int):
            return int(exc.code or 0)
        print(exc.code, file=sys.stderr)
        return 1
    except BaseException:
        traceback.print_exc()
        return 1
    return 0
