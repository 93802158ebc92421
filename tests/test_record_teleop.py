"""teleop_node in its own process on a pseudo-terminal: keys become Actions over DDS.

The test holds the pty's master side (it types), teleop_node gets the slave side as its terminal.
"""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import termios
import threading
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_parse_keys_knows_letters_arrows_and_quit():
    from navhd.nodes.teleop_node import QUIT, parse_keys
    from navhd_msgs.msg import Action

    assert parse_keys("wad s") == [Action.FORWARD, Action.FORWARD_LEFT, Action.FORWARD_RIGHT,
                                   Action.STOP, Action.STOP]
    assert parse_keys("\x1b[A\x1b[D\x1b[C\x1b[B") == [1, 2, 3, 0]
    assert parse_keys("W") == [Action.FORWARD]
    assert parse_keys("xyz\x1b[Z") == []
    assert parse_keys("q") == [QUIT] and parse_keys("\x03") == [QUIT]


def test_refuses_without_a_terminal():
    from rosgraph import node_command

    proc = subprocess.run(node_command("navhd", "teleop_node"), stdin=subprocess.DEVNULL,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "not a terminal" in proc.stderr


def test_keys_drive_and_the_terminal_comes_back():
    from rosgraph import listener, node_command
    from screen_reader import ScreenReader
    from waiting import resend_until

    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, Telemetry

    master, slave = os.openpty()
    before = termios.tcgetattr(slave)
    proc = subprocess.Popen(node_command("navhd", "teleop_node", {"rate": 2.0}), stdin=slave,
                            stdout=slave, stderr=slave, start_new_session=True)
    output = bytearray()

    def drain() -> None:  # the child's log goes to the pty: keep its buffer from filling
        while True:
            try:
                chunk = os.read(master, 4096)
            except OSError:
                return
            if not chunk:
                return
            output.extend(chunk)

    threading.Thread(target=drain, daemon=True).start()
    try:
        with listener() as lst:
            lst.subscribe(Action, ri.ACTION, ri.COMMAND_QOS)

            def timed():
                return lst.timed(f"{ri.ACTION}")

            lst.wait_for(lambda: len(timed()) >= 1, 60, "teleop's first (STOP) action")
            first = timed()[0][1]
            assert first.action == Action.STOP and first.source == Action.SOURCE_TELEOP
            assert first.reason == Action.REASON_COMMANDED
            # Each key is published at once, not at the next 2 Hz tick.
            for keys, expected in ((b"w", Action.FORWARD), (b"\x1b[D", Action.FORWARD_LEFT),
                                   (b"d", Action.FORWARD_RIGHT), (b" ", Action.STOP)):
                n, sent = len(timed()), time.monotonic()
                os.write(master, keys)
                lst.wait_for(lambda n=n, e=expected: any(
                    m.action == e for _t, m in timed()[n:]), 5, f"action {expected}")
                arrived = next(t for t, m in timed()[n:] if m.action == expected)
                assert arrived - sent < 0.25, f"{keys!r} took {arrived - sent:.3f} s"
            # The action in force repeats at 2 Hz: the key's own, then three ticks.
            n = len(timed())
            os.write(master, b"w")

            def since_key() -> list:  # (a tick of STOP may come before the key is read)
                got = timed()[n:]
                first = [i for i, (_t, m) in enumerate(got) if m.action == Action.FORWARD][:1]
                return got[first[0]:] if first else []

            lst.wait_for(lambda: len(since_key()) >= 4, 10, "three 2 Hz repeats of FORWARD")
            after = since_key()
            assert {m.action for _t, m in after} == {Action.FORWARD}
            ticks = np.diff([t for t, _m in after[1:]])
            assert (ticks > 0.35).all(), ticks  # a 2 Hz timer, not a burst
            # A robot's Telemetry (bridge_node's): the view says why the robot stopped itself.
            telemetry = lst.publisher(Telemetry, ri.TELEMETRY, ri.STATUS_QOS)
            stale = Telemetry(watchdog_trips=1, host_action_timeouts=1,
                              stop_reason=Action.REASON_STALE)

            def robot_line() -> list[str]:
                term = ScreenReader(80, 24)  # the pty has no size: AnsiScreen's 80 x 24
                term.feed(output.decode(errors="replace"))
                return [line for line in term.lines() if line.startswith("robot: ")]

            resend_until(lambda: telemetry.publish(stale), robot_line, 10,
                         "the robot's fail-safe on teleop's screen", period=0.5)
            assert robot_line()[0].startswith("robot: last fail-safe STOP STALE (nothing fresh")
            os.write(master, b"q")
            assert proc.wait(15) == 0, output.decode(errors="replace")
            # it left the robot standing: its last word (reliable, sent before it exited)
            lst.wait_for(lambda: timed()[-1][1].action == Action.STOP, 5, "the parting STOP")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, 9)
            proc.wait(5)
        after = termios.tcgetattr(slave)
        os.close(slave)
        os.close(master)
    assert after == before, "teleop_node left the terminal in cbreak mode"


def test_navhd_record_teleop_drives_the_sim_and_records_it(tmp_path):
    """`navhd record --source teleop` on a pseudo-terminal: sim + recorder + viz in the
    background logging to BAG.log, teleop's live view and key help on the terminal."""
    import re
    import struct
    import sys

    from rosgraph import listener
    from screen_reader import ScreenReader
    from waiting import wait_for

    from navhd.bags import read_imitation
    from navhd.ros import interface as ri
    from navhd.teleop_screen import KEY_HELP
    from navhd_msgs.msg import Action, Transition

    bag = tmp_path / "teleop_bag"
    log_file = tmp_path / "teleop_bag.log"
    namespace = "/navhd_test_teleop"
    cols, rows = 100, 36
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, cols, 0, 0))
    proc = subprocess.Popen([sys.executable, "-m", "navhd_bringup", "record", "--source", "teleop",
                             "--out", str(bag), "--namespace", namespace, "--viz-port", "0"],
                            stdin=slave, stdout=slave, stderr=slave, start_new_session=True)
    output = bytearray()
    lock = threading.Lock()

    def drain() -> None:
        while True:
            try:
                chunk = os.read(master, 4096)
            except OSError:
                return
            if not chunk:
                return
            with lock:
                output.extend(chunk)

    threading.Thread(target=drain, daemon=True).start()

    def shown() -> str:
        with lock:
            return output.decode(errors="replace")

    def screen() -> list[str]:
        term = ScreenReader(cols, rows)
        term.feed(shown())
        return term.lines()

    def node_log() -> str:
        return log_file.read_text() if log_file.exists() else ""

    class Record:  # what waiting.wait_for watches
        name = "navhd record"

        def alive(self) -> bool:
            return proc.poll() is None

        @property
        def output(self) -> str:
            return shown() + "\n--- " + str(log_file) + "\n" + node_log()[-3000:]

    record = [Record()]
    try:
        with listener(namespace=namespace) as lst:
            lst.subscribe(Transition, ri.TRANSITION, ri.TRANSITION_QOS)
            # teleop's action topic appears seconds before the sim's: wait for all that the
            # imitation pairs need, or the first keys go unrecorded
            needed = [f"recording {namespace}/{topic} " for topic in
                      ("action", "range_array", "sensor_layout", "transition")]
            wait_for(lambda: all(line in node_log() for line in needed), 60,
                     "the recorder recording actions and ranges (in the node log)", record)
            for key, action in [("w", Action.FORWARD)] * 6 + [("a", Action.FORWARD_LEFT)] * 4 \
                    + [("d", Action.FORWARD_RIGHT)] * 4:
                n = len(lst.messages(ri.TRANSITION))
                os.write(master, key.encode())
                # one key a sim step: the sim took a step with it
                lst.wait_for(lambda n=n, a=action: any(
                    t.action == a for t in lst.messages(ri.TRANSITION)[n:]), 10,
                    f"a sim step with action {action}", record)

            # After all that logging, the terminal still shows the help, the picture, the
            # action in force, the counters, and the node log's tail in its own region.
            def view_is_up() -> bool:
                text = "\n".join(screen())
                counted = re.search(r"episode (\d+) step (\d+)", text)
                seen = {(t.episode, t.step + 1) for t in lst.messages(ri.TRANSITION)}
                return bool("action FORWARD_RIGHT" in text and counted
                            and (int(counted[1]), int(counted[2])) in seen
                            and "-- node logs: " in text and "[recorder_node]" in text)

            wait_for(view_is_up, 10, "the live view with the last action and counters", record)
            lines = screen()
            help_rows = " ".join(line.strip() for line in lines[:3])
            assert KEY_HELP in help_rows, "\n".join(lines)
            walls = [i for i, line in enumerate(lines) if line.startswith("#####")]
            assert len(walls) == 2 and walls[1] - walls[0] >= 10, "\n".join(lines)
            picture = "".join(lines[walls[0]:walls[1] + 1])
            assert any(arrow in picture for arrow in "><^v"), "\n".join(lines)  # the robot
            assert "0" in picture  # a chaser
            assert "sonar: " in "\n".join(lines) and "no frame yet" not in "\n".join(lines)
            header = next(i for i, line in enumerate(lines) if line.startswith("-- node logs: "))
            # the header names the log file (a rule of dashes after it), cut at the screen's
            # width when the path is long (a pytest-xdist worker's tmp path is)
            wanted = f"-- node logs: {log_file}"[:cols]
            assert header > walls[1] and lines[header].startswith(wanted), lines[header]
        raw = shown()
        # the nodes' lines reach the terminal only through the view's log region (each drawn at
        # a position), never as scrolling text
        for name in ("[recorder_node]", "[sim_node]", "[viz_node]", "[bringup]"):
            for m in re.finditer(re.escape(name), raw):
                assert re.search(r"\x1b\[\d+;1H$", raw[max(0, m.start() - 12):m.start()]), \
                    f"{name} written outside the view: {raw[m.start() - 80:m.start() + 80]!r}"
        assert f"recording {namespace}/action" in node_log()
        os.write(master, b"q")
        assert proc.wait(timeout=60) == 0, Record().output[-5000:]
    finally:
        if proc.poll() is None:  # a failed check: stop record and the nodes it started
            os.killpg(proc.pid, signal.SIGINT)  # record's own session (start_new_session)
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
        os.close(slave)
    term = ScreenReader(cols, rows)
    term.feed(shown())
    assert not term.alternate  # the shell's screen is back, as it was plus record's last words
    after = "".join(term.lines())  # a wrapped line's rows run on: no padding between them
    assert f"navhd record: node logs in {log_file}" in after and "train with:" in after
    assert "#####" not in after and KEY_HELP not in after
    assert "exited with" in node_log()  # the runner's stop, logged to the file as well
    obs, actions, stats = read_imitation([bag])
    assert len(obs) >= 5, stats
    assert {1, 2, 3} <= set(actions.tolist()), actions


def test_navhd_record_teleop_refuses_without_a_terminal(tmp_path):
    import sys

    proc = subprocess.run([sys.executable, "-m", "navhd_bringup", "record", "--source", "teleop",
                           "--out", str(tmp_path / "bag")], stdin=subprocess.DEVNULL,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and "stdin is not a terminal" in proc.stderr
    assert not (tmp_path / "bag").exists() and not (tmp_path / "bag.log").exists()
