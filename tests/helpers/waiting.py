"""Synchronization for tests: wait until something has happened, never for a fixed time.

A test that sleeps "long enough" is slow on a quiet machine and flaky on a busy one. These wait
on a condition (a message seen, a counter reached, a process's log line) up to a timeout, and
fail naming what did not happen, with the tail of every watched process's output. ROS-free:
the firmware tests and bench/bench_bridge.py use them too.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from typing import Protocol, TypeVar

T = TypeVar("T")
POLL_S = 0.02


class Watched(Protocol):
    """A process whose death ends a wait early (rosgraph.Process is one)."""

    name: str

    def alive(self) -> bool: ...

    @property
    def output(self) -> str: ...


def _tails(procs: Iterable[Watched]) -> str:
    return "\n".join(f"--- {p.name}\n{p.output[-3000:]}" for p in procs)


def wait_for(
    predicate: Callable[[], T],
    timeout: float,
    what: str,
    procs: Iterable[Watched] = (),
    poll: float = POLL_S,
) -> T:
    """Poll `predicate` until it returns something truthy, and return that.

    Args:
        predicate: the condition; called every `poll` s.
        timeout: s before giving up.
        what: the condition in words, for the failure message ("20 firmware actions").
        procs: processes the condition depends on: one that dies fails the wait at once.
        poll: s between checks.

    Raises:
        AssertionError: the timeout passed, or a process in `procs` died, first.
    """
    procs = list(procs)
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        for p in procs:
            if not p.alive():
                raise AssertionError(f"{p.name} died while waiting for {what}:\n{p.output}")
        if time.monotonic() >= deadline:
            raise AssertionError(
                f"timed out after {timeout} s waiting for {what}\n{_tails(procs)}"
            )
        time.sleep(poll)


def resend_until(
    send: Callable[[], object],
    predicate: Callable[[], T],
    timeout: float,
    what: str,
    procs: Iterable[Watched] = (),
    period: float = 0.1,
    poll: float = POLL_S,
) -> T:
    """`send()` every `period` s until `predicate()` holds (checked every `poll` s): for a
    best-effort message (or one whose receiver may not be matched yet) that is answered when it
    arrives. Returns and raises as `wait_for` does."""
    procs = list(procs)
    deadline = time.monotonic() + timeout
    while True:
        send()
        remaining = deadline - time.monotonic()
        try:
            return wait_for(predicate, min(period, max(remaining, 0.0)), what, procs, poll)
        except AssertionError:
            if any(not p.alive() for p in procs):
                raise  # the message names the process that died
            if time.monotonic() >= deadline:
                raise AssertionError(
                    f"timed out after {timeout} s sending until {what}\n{_tails(procs)}"
                ) from None
