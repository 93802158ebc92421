"""teleop_node: drive the robot (or the sim) from a terminal, for recorded play like the paper's.

Keys (no Enter needed):  w / Up = FORWARD,  a / Left = FORWARD_LEFT,  d / Right = FORWARD_RIGHT,
                         s / Down / space = STOP,  q (or Ctrl-C) = quit.
Publishes:
  action (navhd_msgs/Action, commands QoS)  source SOURCE_TELEOP, reason REASON_COMMANDED: at once
                                            on every key, and the action in force at `rate` Hz
                                            (the robot's watchdog stops it when the link is quiet)
Subscribes (for its own view only; driving needs none of them):
  odom, sensor_layout, range_array, transition, markers/world, markers/chasers
  telemetry (a robot's, from bridge_node): why its fail-safe last stopped it, shown on the
  screen's `robot:` line, or logged when it changes
When stdout is a terminal too (and `screen` is on) it draws, in place, the live picture of the
arena, the robot, the chasers and the sonar echoes, the action in force, the episode counters,
the key help and the last lines of `log_file` (`navhd.teleop_screen`); otherwise it logs the help
and each change of action as lines. It starts in STOP, sends STOP when it quits, and puts the
terminal (and the screen) back as it found it however it ends. With stdin not a terminal (piped,
in the background) it refuses to start: exit status 2, as with a bad parameter.
"""
from __future__ import annotations

import contextlib
import os
import select
import sys
import termios
import time
import tty

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from navhd.actions import ACTION_NAMES
from navhd.ros import interface as ri
from navhd.ros.params import Param, ParameterError, declare
from navhd.ros.scene_feed import SceneFeed
from navhd.scene import SceneState
from navhd.teleop_screen import (
    KEY_HELP,
    AnsiScreen,
    LogTail,
    RobotFailSafe,
    TeleopStatus,
    robot_line,
    screen_lines,
)
from navhd_msgs.msg import Action, Telemetry

QUIT = -1
KEYS = {
    "w": Action.FORWARD, "\x1b[A": Action.FORWARD,
    "a": Action.FORWARD_LEFT, "\x1b[D": Action.FORWARD_LEFT,
    "d": Action.FORWARD_RIGHT, "\x1b[C": Action.FORWARD_RIGHT,
    "s": Action.STOP, " ": Action.STOP, "\x1b[B": Action.STOP,
    "q": QUIT, "\x03": QUIT,
}
NAMES = dict(enumerate(ACTION_NAMES))
HELP = KEY_HELP
REDRAW_S = 0.1  # the screen follows the 5 Hz sensor frames without flicker
REPAINT_S = 1.0  # a full repaint now and then mends anything else written on the terminal
NAN_SCORES = [float("nan")] * Action.NUM_ACTIONS

PARAMS = (
    Param("rate", 10.0, "Hz at which the action in force is repeated", low=0.0,
          low_exclusive=True),
    Param("screen", True, "draw the live view and key help in place when stdout is a terminal"),
    Param("log_file", "", "a file whose last lines the view shows (navhd record's node log)"),
)


def parse_keys(data: str) -> list[int]:
    """Commands in a chunk of terminal input (arrow keys arrive as 3-character escapes)."""
    out, i = [], 0
    while i < len(data):
        if data.startswith("\x1b[", i) and i + 2 < len(data):
            key, i = data[i:i + 3], i + 3
        else:
            key, i = data[i].lower(), i + 1
        if key in KEYS:
            out.append(KEYS[key])
    return out


class Terminal:
    """stdin in cbreak mode (keys one by one, no echo), restored on exit.

    Ctrl-C arrives as a key (ISIG off), so quitting by it still sends the final STOP: a SIGINT
    would shut rclpy down before that STOP could go out.
    """

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.saved = None

    def __enter__(self) -> Terminal:
        self.saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)
        mode = termios.tcgetattr(self.fd)
        mode[3] &= ~termios.ISIG  # lflags
        termios.tcsetattr(self.fd, termios.TCSADRAIN, mode)
        return self

    def __exit__(self, *exc) -> None:
        termios.tcsetattr(self.fd, termios.TCSADRAIN, self.saved)

    def read(self) -> str:
        """Whatever has been typed, without waiting."""
        chunks = []
        while select.select([self.fd], [], [], 0)[0]:
            data = os.read(self.fd, 64)
            if not data:
                break
            chunks.append(data)
        return b"".join(chunks).decode("utf-8", "ignore")


class TeleopNode(Node):
    def __init__(self, terminal: Terminal, screen_fd: int | None = None) -> None:
        super().__init__("teleop_node")
        p = declare(self, PARAMS)
        self.terminal = terminal
        self.action = Action.STOP
        self.quit = False
        self.sent = 0
        self.pub = self.create_publisher(Action, ri.ACTION, ri.COMMAND_QOS)
        self.create_timer(1.0 / p["rate"], self.publish)
        self.create_timer(0.01, self.poll_keys)
        self.screen = AnsiScreen(screen_fd) if p["screen"] and screen_fd is not None else None
        self.log_file = p["log_file"] or None
        self.robot: RobotFailSafe | None = None  # none until a robot's Telemetry comes
        self.create_subscription(Telemetry, ri.TELEMETRY, self.on_telemetry, ri.STATUS_QOS)
        if self.screen is None:
            self.get_logger().info(HELP)
            return
        self.scene = SceneState()
        self.log_tail = LogTail(self.log_file) if self.log_file else None
        self.last_repaint = 0.0
        self.feed = SceneFeed(self, self.scene)  # the same topics as viz_node's view
        self.create_timer(REDRAW_S, self.redraw)

    def poll_keys(self) -> None:
        for command in parse_keys(self.terminal.read()):
            if command == QUIT:
                self.quit = True
                return
            if command != self.action and self.screen is None:  # the screen shows it instead
                self.get_logger().info(NAMES[command])
            self.action = command
            self.publish()

    def on_telemetry(self, msg: Telemetry) -> None:
        robot = RobotFailSafe(msg.stop_reason, msg.watchdog_trips, msg.host_action_timeouts,
                              msg.malformed_actions)
        if self.screen is None and robot != self.robot and robot.stop_reason:
            self.get_logger().warning(robot_line(robot))  # the screen shows it instead
        self.robot = robot

    def publish(self, action: int | None = None) -> None:
        msg = Action(action=self.action if action is None else action, scores=NAN_SCORES,
                     model_version=0, source=Action.SOURCE_TELEOP,
                     reason=Action.REASON_COMMANDED)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub.publish(msg)
        self.sent += 1

    def redraw(self) -> None:
        assert self.screen is not None
        if self.log_tail is not None:
            self.log_tail.poll()
        cols, rows = self.screen.size()
        status = TeleopStatus(self.action, self.sent, self.log_file, self.robot)
        log = list(self.log_tail.lines) if self.log_tail is not None else []
        now = time.monotonic()
        repaint = now - self.last_repaint >= REPAINT_S
        if repaint:
            self.last_repaint = now
        self.screen.draw(screen_lines(self.scene, status, log, cols, rows), force=repaint)


def main(args=None) -> int:
    fd = sys.stdin.fileno()
    if not os.isatty(fd):
        print("teleop_node: stdin is not a terminal; run it in a terminal to drive with the "
              "keyboard (ros2 run navhd teleop_node)", file=sys.stderr)
        return 2
    out = sys.stdout.fileno()
    rclpy.init(args=args)
    node = None
    status = 0
    try:
        with Terminal(fd) as terminal:
            node = TeleopNode(terminal, out if os.isatty(out) else None)
            with node.screen or contextlib.nullcontext():
                while rclpy.ok() and not node.quit:
                    rclpy.spin_once(node, timeout_sec=0.05)
                if rclpy.ok():  # leave the robot standing, not driving (SIGTERM: too late)
                    node.publish(Action.STOP)
                    time.sleep(0.2)  # let the reliable STOP reach its subscribers first
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterError as exc:  # as ri.spin_node reports it
        print(f"error: {exc}", file=sys.stderr, flush=True)
        status = 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == "__main__":
    sys.exit(main())
