"""Progress bars only on a terminal; a plain line every few seconds anywhere else.

tqdm redraws its bar with carriage returns, which a log file (CI, `navhd ... > run.log`, the
runner's `[name]` prefixes) keeps as thousands of frames on one line. `progress()` returns tqdm
when the stream is a terminal, else a `LineProgress` with the same calls (update, set_postfix,
close) that prints one line every `every_s` seconds and at the end.
"""

from __future__ import annotations

import sys
import time
from typing import IO, Any

LINE_EVERY_S = 5.0


class LineProgress:
    """`desc: n/total unit (k=v ...)`, at most every `every_s` s, and once more at close()."""

    def __init__(self, total: int | None, initial: int = 0, unit: str = "it", desc: str = "",
                 stream: IO[str] | None = None, every_s: float = LINE_EVERY_S,
                 clock=time.monotonic) -> None:
        self.total, self.n, self.unit, self.desc = total, initial, unit, desc
        self.stream = stream if stream is not None else sys.stderr
        self.every_s, self.clock = every_s, clock
        self.postfix = ""
        self._last = clock()
        self._closed = False

    def update(self, n: int = 1) -> None:
        self.n += n
        if self.clock() - self._last >= self.every_s:
            self._print()

    def set_postfix(self, **values: Any) -> None:
        self.postfix = " ".join(f"{k}={v}" for k, v in values.items())

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._print()

    def line(self) -> str:
        done = f"{self.n}/{self.total}" if self.total is not None else f"{self.n}"
        head = f"{self.desc}: " if self.desc else ""
        return f"{head}{done} {self.unit}" + (f" ({self.postfix})" if self.postfix else "")

    def _print(self) -> None:
        self._last = self.clock()
        print(self.line(), file=self.stream, flush=True)


def progress(total: int | None, *, initial: int = 0, unit: str = "it", desc: str = "",
             enabled: bool = True, stream: IO[str] | None = None,
             every_s: float = LINE_EVERY_S):
    """A tqdm bar on a terminal, a LineProgress elsewhere (`enabled=False`: silent tqdm)."""
    out = stream if stream is not None else sys.stderr
    if enabled and not _is_terminal(out):
        return LineProgress(total, initial, unit, desc, out, every_s)
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit=unit, desc=desc or None, file=out,
                disable=not enabled, dynamic_ncols=True)


def _is_terminal(stream: IO[str]) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # closed or not a file
        return False
