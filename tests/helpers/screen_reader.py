"""A small terminal emulator for tests: what a person would see after a stream of output.

It knows what `navhd.teleop_screen` writes (CUP `ESC[r;cH`, EL `ESC[K`, ED `ESC[2J`, the
alternate-screen and cursor modes `ESC[?...h/l`, 1049 keeping the normal screen aside) and plain
text with CR / LF (scrolling at the bottom), which is how any stray log line would land. Other
escapes are skipped.
"""
from __future__ import annotations

import re

_ESCAPE = re.compile(r"\x1b\[([?0-9;]*)([@-~])")


class ScreenReader:
    def __init__(self, cols: int, rows: int) -> None:
        self.cols, self.rows = cols, rows
        self.grid = [[" "] * cols for _ in range(rows)]
        self.row = self.col = 0
        self._cursor = (0, 0)
        self.alternate = False
        self._main: list[list[str]] | None = None  # the normal screen while the alternate shows

    def feed(self, text: str) -> None:
        i = 0
        while i < len(text):
            m = _ESCAPE.match(text, i)
            if m:
                self._escape(m.group(1), m.group(2))
                i = m.end()
                continue
            ch = text[i]
            i += 1
            if ch == "\r":
                self.col = 0
            elif ch == "\n":
                self._line_feed()
            elif ch >= " ":
                if self.col >= self.cols:  # deferred wrap, as xterm does
                    self.col = 0
                    self._line_feed()
                self.grid[self.row][self.col] = ch
                self.col += 1

    def lines(self) -> list[str]:
        return ["".join(row) for row in self.grid]

    def _line_feed(self) -> None:
        if self.row == self.rows - 1:
            self.grid = self.grid[1:] + [[" "] * self.cols]
        else:
            self.row += 1

    def _escape(self, params: str, final: str) -> None:
        if params.startswith("?"):
            if params[1:] == "1049" and (final == "h") != self.alternate:
                self.alternate = final == "h"
                if self.alternate:  # xterm: save the cursor, switch to a cleared screen
                    self._main, self._cursor = self.grid, (self.row, self.col)
                    self.grid = [[" "] * self.cols for _ in range(self.rows)]
                else:
                    self.grid, (self.row, self.col) = self._main or self.grid, self._cursor
            return
        numbers = [int(p) if p else 0 for p in params.split(";")] if params else []
        if final == "H":
            r, c = (numbers + [1, 1])[:2]
            self.row, self.col = min(max(r, 1), self.rows) - 1, min(max(c, 1), self.cols) - 1
        elif final == "K":
            for c in range(self.col, self.cols):
                self.grid[self.row][c] = " "
        elif final == "J" and numbers[:1] == [2]:
            self.grid = [[" "] * self.cols for _ in range(self.rows)]
