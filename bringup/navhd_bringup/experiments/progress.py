"""One progress display over a whole grid: episodes of every run (training and test) together.

On a terminal it is a tqdm bar; otherwise (a log file, CI) a plain line every `log_every`
seconds and at the end, so logs hold no carriage-return redraws.
"""
from __future__ import annotations

import sys
import time
from typing import TextIO


def _clock(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


class GridProgress:
    def __init__(self, label: str, total_episodes: int, total_units: int, *,
                 stream: TextIO | None = None, log_every: float = 30.0) -> None:
        self.label, self.total, self.units = label, max(total_episodes, 1), total_units
        self.stream = stream if stream is not None else sys.stderr
        self.log_every = log_every
        self.t0 = time.monotonic()
        self._last_log = self.t0
        self._state = (0, 0, 0)
        self._start_done: int | None = None
        self.bar = None
        if self.stream.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, unit="ep", desc=label, file=self.stream,
                            dynamic_ncols=True, smoothing=0.05)

    def update(self, episodes: int, units_done: int, running: int) -> None:
        episodes = min(episodes, self.total)
        if self._start_done is None:
            self._start_done = episodes  # for the rate: episodes done before this pass
        self._state = (episodes, units_done, running)
        if self.bar is not None:
            self.bar.n = episodes
            self.bar.set_postfix_str(f"units {units_done}/{self.units}, {running} running",
                                     refresh=False)
            self.bar.refresh()
        elif time.monotonic() - self._last_log >= self.log_every:
            self._log()

    def _log(self) -> None:
        episodes, done, running = self._state
        elapsed = time.monotonic() - self.t0
        gained = episodes - (self._start_done or 0)
        eta = ""
        if gained > 0 and episodes < self.total:
            eta = f", eta {_clock(elapsed / gained * (self.total - episodes))}"
        self._last_log = time.monotonic()
        print(f"{self.label}: {episodes}/{self.total} episodes "
              f"({100.0 * episodes / self.total:.1f}%), units {done}/{self.units} done, "
              f"{running} running, elapsed {_clock(elapsed)}{eta}", file=self.stream, flush=True)

    def write(self, line: str) -> None:
        if self.bar is not None:
            self.bar.write(line, file=self.stream)
        else:
            print(line, file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        else:
            self._log()
