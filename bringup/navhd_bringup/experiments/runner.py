"""Runs experiments: specs expanded into units (plan.py), units run as processes, `jobs` at a time.

Every unit is its own process (`navhd train`, a test worker, the dataset worker, the firmware
bench), started in this process group and set to die with this process, so killing the runner's
group or the runner itself stops all of them; a rerun reads what is on disk and goes on from
there (units.py). `python -m` units fork from a zygote that imported torch once (zygote.py);
NAVHD_EXPERIMENT_ZYGOTE=0 starts every unit as a fresh interpreter instead. After each unit
ends, its experiment's CSVs are rebuilt (csvfiles.py).
Results of different units never depend on the order or the parallelism they ran in: each
process seeds itself from its own spec entry.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TextIO

from navhd_bringup.experiments.csvfiles import write_tables
from navhd_bringup.experiments.plan import Pass, Plan, expand, load_with_sources
from navhd_bringup.experiments.progress import GridProgress
from navhd_bringup.experiments.runs import write_json
from navhd_bringup.experiments.spec import SpecError
from navhd_bringup.experiments.units import RunConflict, Unit, command_text
from navhd_bringup.experiments.zygote import UNIT_ENV, Zygote, ZygoteChild, die_with_parent

POLL_S = 0.25
LOG_TAIL_LINES = 15


@dataclass
class _Running:
    unit: Unit
    proc: subprocess.Popen | ZygoteChild
    argv: list[str]
    log: IO[str]
    started: float
    work: str


@contextlib.contextmanager
def _locked(results: Path, experiments: list[str]) -> Iterator[None]:
    """One runner per experiment folder at a time (a second would train into the same runs)."""
    lock_dir = results / ".locks"
    lock_dir.mkdir(parents=True, exist_ok=True)
    handles = []
    try:
        for name in sorted(experiments):
            f = (lock_dir / f"{name}.lock").open("w")
            handles.append(f)
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise SpecError(f"another `navhd experiment` is running on {results / name}; "
                                "wait for it or stop it first") from None
        yield
    finally:
        for f in handles:
            f.close()


class Runner:
    def __init__(self, names: list[str], opts: Pass, *, jobs: int = 2, log_every: float = 30.0,
                 stream: TextIO | None = None) -> None:
        self.opts, self.jobs = opts, max(1, jobs)
        self.stream = stream if stream is not None else sys.stderr
        self.specs = load_with_sources(names)
        self.wanted = list(dict.fromkeys(self._canonical(n) for n in names))
        self.plan: Plan = expand(self.specs, self.wanted, opts)
        self.goal: Plan = expand(self.specs, list(self.specs), opts, goal=True)
        self.log_every = log_every
        self.state: dict[str, str] = {}
        self.work: dict[str, str | None] = {}
        self.failures: list[str] = []
        self.skips: list[str] = []
        self.zygote = Zygote() if os.environ.get("NAVHD_EXPERIMENT_ZYGOTE", "1") != "0" else None
        self.told_broken = False

    def _canonical(self, name: str) -> str:
        from navhd_bringup.experiments.spec import load_spec

        return load_spec(name).name

    def check(self) -> list[str]:
        """Conflicts between the files on disk and the specs (nothing runs if there is one)."""
        problems = []
        for unit in self.plan.units.values():
            try:
                unit.check()
            except RunConflict as exc:
                problems.append(str(exc))
        return problems

    def describe(self) -> list[str]:
        """The dry run: what each unit would do now."""
        lines = []
        for unit in self.plan.units.values():
            reason = unit.skip_reason()
            if reason:
                lines.append(f"{unit.key}: skip ({reason})")
                continue
            pending_deps = [d.key for d in unit.deps if d.needs_work() is not None]
            if pending_deps:
                lines.append(f"{unit.key}: after {', '.join(pending_deps)}")
                continue
            work = unit.needs_work()
            lines.append(f"{unit.key}: complete" if work is None else
                         f"{unit.key}: {work}: {command_text(unit.command())}")
        return lines

    # -- the run --------------------------------------------------------------------------

    def run(self) -> int:
        with _locked(self.opts.results, list(self.specs)), self._zygote():
            problems = self.check()
            if problems:
                for p in problems:
                    print(f"navhd experiment: {p}", file=self.stream)
                return 2
            for name in self.wanted:
                self._tables(name)
            return self._loop()

    @contextlib.contextmanager
    def _zygote(self) -> Iterator[None]:
        """The zygote, started before planning where a unit will need it, ended after."""
        if self.zygote is not None and any(
                u.skip_reason() is None and u.needs_work() is not None
                for u in self.plan.units.values()):
            self.zygote.warm()
        try:
            yield
        finally:
            if self.zygote is not None:
                self.zygote.stop()

    def _loop(self) -> int:
        units = list(self.plan.units.values())
        for u in units:
            reason = u.skip_reason()
            self.state[u.key] = "skipped" if reason else "waiting"
            if reason:
                self._book_skip(u, reason)
        progress = GridProgress(", ".join(self.wanted), sum(u.episodes_total for u in units),
                                len(units), stream=self.stream, log_every=self.log_every)
        running: dict[str, _Running] = {}
        touched: set[str] = set()
        previous = signal.signal(signal.SIGTERM, _raise_interrupt)
        try:
            while True:
                self._start_ready(units, running, progress)
                for key in [k for k, r in running.items() if r.proc.poll() is not None]:
                    r = running.pop(key)
                    self._finished(r, progress)
                    touched.add(r.unit.experiment)
                if not running and not any(s == "waiting" for s in self.state.values()):
                    break
                progress.update(self._episodes(units), self._units_done(), len(running))
                time.sleep(POLL_S)
        except KeyboardInterrupt:
            self._stop(running, progress)
            for name in sorted(touched | set(self.wanted)):
                self._tables(name)
            progress.close()
            print("navhd experiment: interrupted; the same command resumes", file=self.stream)
            return 130
        finally:
            signal.signal(signal.SIGTERM, previous)
        progress.update(self._episodes(units), self._units_done(), 0)
        progress.close()
        for name in sorted(touched | set(self.wanted)):
            self._tables(name)
        for line in self.skips:
            print(f"navhd experiment: skipped {line}", file=self.stream)
        for line in self.failures:
            print(f"navhd experiment: FAILED {line}", file=self.stream)
        return 1 if self.failures else 0

    def _start_ready(self, units: list[Unit], running: dict[str, _Running],
                     progress: GridProgress) -> None:
        for u in units:
            if self.state[u.key] != "waiting":
                continue
            deps = [(d.key, self.state[d.key]) for d in u.deps]
            bad = [(k, s) for k, s in deps if s in ("failed", "skipped")]
            if bad:
                self.state[u.key] = "skipped"
                self._book_skip(u, f"needs {bad[0][0]}, which {bad[0][1]}")
                continue
            if any(s != "ok" for _, s in deps):
                continue
            if u.key not in self.work:
                self.work[u.key] = u.needs_work()
            work = self.work[u.key]
            if work is None:
                self.state[u.key] = "ok"
                continue
            if len(running) >= self.jobs:
                continue
            running[u.key] = self._launch(u, work, progress)
            self.state[u.key] = "running"
            progress.write(f"{u.key}: {work}")

    def _launch(self, u: Unit, work: str, progress: GridProgress) -> _Running:
        argv = u.prepare()
        u.log.parent.mkdir(parents=True, exist_ok=True)
        log = u.log.open("a")
        log.write(f"=== {command_text(argv)}\n")
        log.flush()
        env = {**os.environ, **UNIT_ENV}
        proc: subprocess.Popen | ZygoteChild | None = None
        if self.zygote is not None:
            proc = self.zygote.start(argv, u.log, env)
            if self.zygote.broken is not None and not self.told_broken:
                progress.write(f"navhd experiment: no zygote ({self.zygote.broken}); units "
                               "start as fresh interpreters")
                self.told_broken = True
        if proc is None:
            proc = subprocess.Popen([sys.executable, *argv], stdin=subprocess.DEVNULL,
                                    stdout=log, stderr=subprocess.STDOUT, env=env,
                                    preexec_fn=die_with_parent)
        return _Running(u, proc, argv, log, time.monotonic(), work)

    def _finished(self, r: _Running, progress: GridProgress) -> None:
        r.log.close()
        wall = time.monotonic() - r.started
        u = r.unit
        error = u.finish(r.proc.wait())  # it has ended: no wait
        book = u.book()
        book.update(commands=[*book.get("commands", []), command_text(r.argv)],
                    wall_s=round(float(book.get("wall_s", 0.0)) + wall, 3),
                    status="failed" if error else "done", error=error or "")
        write_json(u.book_path, book)
        if error:
            self.state[u.key] = "failed"
            self.failures.append(f"{u.key}: {error} (log: {u.log})")
            progress.write(f"{u.key}: FAILED after {wall:.1f} s: {error}\n{_tail(u.log)}")
        else:
            self.state[u.key] = "ok"
            progress.write(f"{u.key}: {r.work} done in {wall:.1f} s")
        self._tables(u.experiment)

    def _stop(self, running: dict[str, _Running], progress: GridProgress) -> None:
        for r in running.values():
            if r.proc.poll() is None:
                r.proc.terminate()
        deadline = time.monotonic() + 10.0
        for r in running.values():
            try:
                r.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                r.proc.kill()
                r.proc.wait()
            r.log.close()

    def _book_skip(self, u: Unit, reason: str) -> None:
        self.skips.append(f"{u.key}: {reason}")
        if u.needs_work() is not None:
            write_json(u.book_path, {**u.book(), "status": "skipped", "error": reason})

    def _episodes(self, units: list[Unit]) -> int:
        return sum(u.episodes_done() for u in units)

    def _units_done(self) -> int:
        return sum(s in ("ok", "failed", "skipped") for s in self.state.values())

    def _tables(self, experiment: str) -> None:
        exp_dir = self.opts.results / experiment
        if not exp_dir.is_dir():
            return
        spec = self.specs[experiment]
        text = spec.path.read_text() if spec.path is not None else None
        write_tables(exp_dir, self.goal.owned.get(experiment, []),
                     text if experiment in self.wanted else None)


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _tail(path: Path) -> str:
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    return "\n".join("    " + line for line in lines[-LOG_TAIL_LINES:])
