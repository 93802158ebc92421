"""Teleop's own live view, ROS-free: the scene, the action, the counters and the key help, drawn
in place on the terminal with plain ANSI escapes (no curses window, no other program).

`screen_lines` is the whole layout as a pure function (scene + status -> exactly `rows` lines of
exactly `cols` characters), top to bottom:

    the key help (wrapped to the width, always kept)
    the action in force and how many were sent; the episode counters (from `transition`)
    the robot's fail-safe, from its Telemetry (only once one came: a robot behind bridge_node)
    the nearest sonar echo
    the picture (`navhd.scene.text_view`, in the arena's aspect)
    the last lines of the node log (only with a log file and room for it)

`AnsiScreen` puts those lines on a terminal (the alternate screen, so the shell's scrollback
comes back untouched) and `LogTail` follows the file where `navhd record` sends the other nodes'
log lines, so they show in a bounded region instead of scrolling the help away.
"""

from __future__ import annotations

import math
import os
import re
import textwrap
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from navhd.actions import ACTION_NAMES, STOP_REASON_NONE, stop_reason_text
from navhd.scene import SceneState, text_view

KEY_HELP = ("teleop: w/Up forward, a/Left forward-left, d/Right forward-right, "
            "s/Down/space stop, q quit")
LOG_LINES = 5  # lines of the node log kept under the picture
MIN_PICTURE = (10, 5)  # cols, rows: what text_view needs
CELL_ASPECT = 2.0  # a terminal cell is about twice as tall as it is wide
_CONTROL = re.compile(r"\x1b\[[0-?]*[ -/]*[@-~]|\x1b.|[\x00-\x08\x0b-\x1f\x7f]")
# rcutils' "[INFO] [1797400352.19] [ns.recorder_node]: " prefix: the runner's "[name]" says who
_ROS_PREFIX = re.compile(r"\[(DEBUG|INFO|WARN|ERROR|FATAL)\] \[[\d.]+\] \[[^\]]*\]: ")


@dataclass
class RobotFailSafe:
    """The robot's fail-safe as its latest Telemetry reports it (navhd_msgs/Telemetry fields)."""

    stop_reason: int = STOP_REASON_NONE
    watchdog_trips: int = 0
    host_action_timeouts: int = 0
    malformed_actions: int = 0


@dataclass
class TeleopStatus:
    """What teleop itself knows: the action in force and how many it has sent; and the robot's
    fail-safe (None until a Telemetry came: the sim sends none)."""

    action: int = 0
    sent: int = 0
    log_path: str | None = None
    robot: RobotFailSafe | None = None


def clean(line: str) -> str:
    """A log line safe and short to draw: no escape sequences or control characters, tabs as
    spaces, and ROS's level/stamp/logger prefix cut to the level (none for INFO)."""
    text = _CONTROL.sub("", line.expandtabs(4).rstrip("\r\n"))
    return _ROS_PREFIX.sub(lambda m: "" if m[1] == "INFO" else f"{m[1]}: ", text)


def robot_line(r: RobotFailSafe) -> str:
    """Why the robot last stopped by itself, and how often its watchdog did."""
    if r.stop_reason == STOP_REASON_NONE:
        return f"robot: no fail-safe stop (watchdog trips {r.watchdog_trips})"
    return (f"robot: last fail-safe STOP {stop_reason_text(r.stop_reason)}; host timeouts "
            f"{r.host_action_timeouts}, malformed {r.malformed_actions}, "
            f"watchdog trips {r.watchdog_trips}")


def status_lines(scene: SceneState, status: TeleopStatus) -> list[str]:
    c = scene.counters
    name = ACTION_NAMES[status.action] if 0 <= status.action < len(ACTION_NAMES) else "?"
    lines = [f"action {name}  (sent {status.sent})",
             f"episode {c.episode} step {c.step}  reward {c.episode_reward:+.1f} "
             f"(total {c.total_reward:+.1f})  episodes done {c.episodes_done}  "
             f"collisions {c.collisions}"]
    if status.robot is not None:
        lines.append(robot_line(status.robot))
    return lines


def sonar_line(scene: SceneState) -> str:
    if scene.ranges is None or scene.layout is None:
        return "sonar: no frame yet"
    echoes = [(r, s.frame_id) for r, s in zip(scene.ranges, scene.layout.sensors, strict=False)
              if math.isfinite(r)]
    n = len(scene.ranges)
    if not echoes:
        return f"sonar: no echo on any of {n}"
    r, frame = min(echoes)
    return f"sonar: nearest {r:.2f} m ({frame}), echoes on {len(echoes)}/{n}"


def picture_size(arena: tuple[float, float] | None, cols: int, rows: int) -> tuple[int, int]:
    """The largest (cols, rows) within the room that keeps the arena's aspect on screen."""
    width, height = arena or (2.0, 2.0)
    want_cols = round(rows * CELL_ASPECT * width / height)
    if want_cols <= cols:
        return max(want_cols, MIN_PICTURE[0]), rows
    return cols, max(round(cols * height / (width * CELL_ASPECT)), MIN_PICTURE[1])


def screen_lines(scene: SceneState, status: TeleopStatus, log: Sequence[str] = (),
                 cols: int = 80, rows: int = 24) -> list[str]:
    """The whole screen: exactly `rows` lines, each exactly `cols` characters (space padded).

    The key help comes first and is the last thing given up for room; the log region (a header
    and up to LOG_LINES lines) is dropped before the picture shrinks below MIN_PICTURE.
    """
    if cols < 1 or rows < 1:
        raise ValueError(f"a screen needs at least 1 x 1 characters, got {cols} x {rows}")
    lines = textwrap.wrap(KEY_HELP, cols, break_on_hyphens=False) or [""]
    lines += [*status_lines(scene, status), sonar_line(scene)]
    room = rows - len(lines)
    tail = [clean(line) for line in log][-LOG_LINES:] if status.log_path else []
    region: list[str] = []
    if status.log_path and room - (1 + LOG_LINES) >= MIN_PICTURE[1]:
        # a fixed-height region, so the picture does not jump as the first lines arrive
        region = [f"-- node logs: {status.log_path} ".ljust(cols, "-")] + tail
        region += [""] * (1 + LOG_LINES - len(region))
        room -= len(region)
    if room >= MIN_PICTURE[1] and cols >= MIN_PICTURE[0]:
        if scene.arena is None and scene.pose is None:
            lines += ["waiting for the sim's world and odometry ..."]
        else:
            pic_cols, pic_rows = picture_size(scene.arena, cols, room)
            lines += text_view(scene, pic_cols, pic_rows)
    elif rows > len(lines):
        lines += ["(terminal too small for the picture)"]
    lines += [""] * max(0, rows - len(lines) - len(region)) + region
    return [line[:cols].ljust(cols) for line in lines[:rows]]


class LogTail:
    """The last `keep` complete lines of a growing text file (it may not exist yet)."""

    def __init__(self, path: str | os.PathLike, keep: int = LOG_LINES) -> None:
        self.path = Path(path)
        self.lines: deque[str] = deque(maxlen=keep)
        self._offset = 0
        self._partial = b""

    def poll(self) -> bool:
        """Read what was appended since the last call; True when new lines arrived."""
        try:
            with self.path.open("rb") as f:
                f.seek(self._offset)
                data = f.read()
        except FileNotFoundError:
            return False
        if not data:
            return False
        self._offset += len(data)
        *complete, self._partial = (self._partial + data).split(b"\n")
        self.lines.extend(line.decode("utf-8", "replace") for line in complete)
        return bool(complete)


class AnsiScreen:
    """Draws `screen_lines` frames on a terminal file descriptor, in place.

    Enter switches to the alternate screen and hides the cursor; exit undoes both however the
    program ends. Only changed frames are written; `draw(force=True)` repaints everything (after
    something else may have written on the terminal).
    """

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self._last: list[str] | None = None
        self._size: tuple[int, int] | None = None

    def size(self) -> tuple[int, int]:
        try:
            cols, rows = os.get_terminal_size(self.fd)
        except OSError:
            return 80, 24
        return (cols or 80), (rows or 24)

    def __enter__(self) -> AnsiScreen:
        self._write("\x1b[?1049h\x1b[?25l\x1b[2J")
        return self

    def __exit__(self, *exc) -> None:
        self._write("\x1b[?25h\x1b[?1049l")

    def draw(self, lines: list[str], force: bool = False) -> None:
        if lines == self._last and not force:
            return
        self._write(frame(lines, None if force else self._last))
        self._last = lines

    def _write(self, text: str) -> None:
        data = text.encode()
        while data:
            data = data[os.write(self.fd, data):]


def frame(lines: list[str], previous: list[str] | None = None) -> str:
    """The escapes that turn a terminal showing `previous` (None: anything) into `lines`.

    Each changed row is addressed by position (CUP), so nothing scrolls; a full-width row is
    written whole rather than cleared to its end, since clearing from the last column would
    erase that column's character.
    """
    full = previous is None or len(previous) != len(lines)
    out = ["\x1b[2J"] if full else []
    for row, line in enumerate(lines):
        if full or previous is None or previous[row] != line:
            text = line.rstrip(" ")
            out.append(f"\x1b[{row + 1};1H{text}" + ("\x1b[K" if len(text) < len(line) else ""))
    return "".join(out)
