"""teleop's live view as a pure function (scene + status -> screen lines), its ANSI frames read
back by a terminal emulator, and the log tail over a real growing file."""
from __future__ import annotations

import math

import pytest
from screen_reader import ScreenReader

from navhd.layout import default_layout
from navhd.scene import Counters, Disc, SceneState
from navhd.teleop_screen import (
    KEY_HELP,
    LOG_LINES,
    LogTail,
    RobotFailSafe,
    TeleopStatus,
    clean,
    frame,
    screen_lines,
)

LAYOUT = default_layout()


def scene() -> SceneState:
    counters = Counters()
    counters.add(0, 0, 1.0, False, False)
    counters.add(0, 1, -10.0, True, False)
    counters.add(1, 0, 0.5, False, False)
    return SceneState(arena=(2.0, 1.5), obstacles=[Disc("obstacles_0", 0.5, 0.5, 0.1)],
                      chasers=[Disc("chasers_0", 1.5, 1.0, 0.12)], pose=(1.0, 0.75, 0.0),
                      layout=LAYOUT, ranges=[0.3] + [math.inf] * (len(LAYOUT) - 1),
                      counters=counters)


def help_text(lines: list[str]) -> str:
    return " ".join(line.strip() for line in lines)


@pytest.mark.parametrize("cols, rows", [(80, 24), (120, 40), (40, 12), (30, 6), (12, 3)])
def test_the_screen_is_exactly_the_terminal_size_and_starts_with_the_key_help(cols, rows):
    lines = screen_lines(scene(), TeleopStatus(1, 7, "out/bag.log"), ["a log line"], cols, rows)
    assert len(lines) == rows and all(len(line) == cols for line in lines)
    if rows >= 6:
        assert KEY_HELP in help_text(lines[:rows])


def test_the_picture_status_and_log_region_on_an_80_by_30_screen():
    log = [f"[recorder_node] line {i}" for i in range(12)]
    lines = screen_lines(scene(), TeleopStatus(3, 42, "out/bag.log"), log, 80, 30)
    help_rows = [i for i, line in enumerate(lines) if "q quit" in line]
    assert help_rows and help_rows[0] <= 1  # the help is on top
    text = "\n".join(lines)
    assert "action FORWARD_RIGHT  (sent 42)" in text
    assert "episode 1 step 1" in text and "episodes done 1  collisions 1" in text
    assert "sonar: nearest 0.30 m (sonar_front), echoes on 1/8" in text
    walls = [i for i, line in enumerate(lines) if line.startswith("####")]
    assert len(walls) == 2, text  # the arena's top and bottom edge
    picture = lines[walls[0]:walls[1] + 1]
    assert ">" in "".join(picture) and "o" in "".join(picture) and "0" in "".join(picture)
    wide = len(picture[0].rstrip())
    assert 1.1 < wide / len(picture) / 2 < 1.6  # the arena's 4:3, with cells twice as tall
    # the log region: a header naming the file, then the last LOG_LINES lines, at the bottom
    header = next(i for i, line in enumerate(lines) if line.startswith("-- node logs: out/bag"))
    assert header > walls[1]
    assert [line.rstrip() for line in lines[header + 1:header + 1 + LOG_LINES]] == log[-LOG_LINES:]
    assert header + LOG_LINES == len(lines) - 1


def test_no_log_region_without_a_log_file_and_none_pushes_out_the_picture():
    no_file = screen_lines(scene(), TeleopStatus(), ["x"], 80, 24)
    assert not any(line.startswith("-- node logs") for line in no_file)
    # too short for picture and log: the log region goes, the picture stays
    short = screen_lines(scene(), TeleopStatus(log_path="f.log"), ["x"], 80, 12)
    assert not any(line.startswith("-- node logs") for line in short)
    assert sum(line.startswith("#") for line in short) >= 5


def test_an_empty_world_says_it_waits_and_a_tiny_terminal_says_it_is_too_small():
    waiting = screen_lines(SceneState(), TeleopStatus(), [], 80, 24)
    assert any("waiting for the sim" in line for line in waiting)
    assert any("sonar: no frame yet" in line for line in waiting)
    tiny = screen_lines(scene(), TeleopStatus(), [], 80, 7)
    assert any("too small for the picture" in line for line in tiny)
    with pytest.raises(ValueError):
        screen_lines(scene(), TeleopStatus(), [], 0, 10)


def test_the_robot_line_says_why_the_robot_stopped_once_its_telemetry_came():
    from navhd.actions import REASON_STALE

    without = screen_lines(scene(), TeleopStatus(1, 7), [], 100, 30)
    assert not any(line.startswith("robot:") for line in without)  # the sim sends no Telemetry
    fine = screen_lines(scene(), TeleopStatus(1, 7, robot=RobotFailSafe()), [], 100, 30)
    assert "robot: no fail-safe stop (watchdog trips 0)" in help_text(fine)
    stopped = RobotFailSafe(stop_reason=REASON_STALE, watchdog_trips=2, host_action_timeouts=2)
    lines = screen_lines(scene(), TeleopStatus(1, 7, robot=stopped), [], 120, 30)
    assert len(lines) == 30 and all(len(line) == 120 for line in lines)
    (robot,) = [line.strip() for line in lines if line.startswith("robot:")]
    assert robot == ("robot: last fail-safe STOP STALE (nothing fresh for the 500 ms watchdog); "
                     "host timeouts 2, malformed 0, watchdog trips 2")


def test_log_lines_lose_their_escapes_and_control_characters():
    assert clean("\x1b[31m[WARN]\x1b[0m x\ty\r\n") == "[WARN] x   y"
    assert clean("bell\x07 ok") == "bell ok"
    ros = "[recorder_node] [{}] [1797400352.193798062] [ns.recorder_node]: recording /ns/odom"
    assert clean(ros.format("INFO")) == "[recorder_node] recording /ns/odom"
    assert clean(ros.format("WARN")) == "[recorder_node] WARN: recording /ns/odom"


def test_frames_draw_the_lines_in_place_and_only_what_changed():
    first = screen_lines(scene(), TeleopStatus(1, 1), [], 60, 20)
    term = ScreenReader(60, 20)
    term.feed("some earlier output\r\n" * 30)  # a terminal that was scrolling
    term.feed(frame(first))
    assert term.lines() == first
    moved = scene()
    moved.pose = (0.5, 1.2, math.pi / 2)
    second = screen_lines(moved, TeleopStatus(2, 2), [], 60, 20)
    update = frame(second, first)
    assert "\x1b[2J" not in update and len(update) < len(frame(second))
    term.feed(update)
    assert term.lines() == second


def test_the_log_tail_follows_a_growing_file(tmp_path):
    path = tmp_path / "nodes.log"
    tail = LogTail(path, keep=3)
    assert not tail.poll() and list(tail.lines) == []  # no file yet
    path.write_text("one\ntwo\nthr")
    assert tail.poll() and list(tail.lines) == ["one", "two"]
    with path.open("a") as f:
        f.write("ee\nfour\nfive\n")
    assert tail.poll() and list(tail.lines) == ["three", "four", "five"]
    assert not tail.poll()
