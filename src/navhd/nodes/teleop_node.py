"""teleop_node: drive the robot (or the sim) from a terminal, for recorded play like the paper's.

Keys (no Enter needed):  w / Up = FORWARD,  a / Left = FORWARD_LEFT,  d / Right = FORWARD_RIGHT,
                         s / Down / space = STOP,  q (or Ctrl-C) = quit.
Publishes:
  action (navhd_msgs/Action, commands QoS)  source SOURCE_TELEOP, reason REASON_COMMANDED: at once
                                            on every key, and the action in force at `rate` Hz
                                            (the robot's watchdog stops it when the link is quiet)
It starts in STOP, sends STOP when it quits, and puts the terminal back as it found it however it
ends. With stdin not a terminal (piped, in the background) it refuses to start: exit status 2,
as with a bad parameter.
"""
from __future__ import annotations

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
from navhd_msgs.msg import Action

QUIT = -1
KEYS = {
    "w": Action.FORWARD, "\x1b[A": Action.FORWARD,
    "a": Action.FORWARD_LEFT, "\x1b[D": Action.FORWARD_LEFT,
    "d": Action.FORWARD_RIGHT, "\x1b[C": Action.FORWARD_RIGHT,
    "s": Action.STOP, " ": Action.STOP, "\x1b[B": Action.STOP,
    "q": QUIT, "\x03": QUIT,
}
NAMES = dict(enumerate(ACTION_NAMES))
HELP = ("teleop: w/Up forward, a/Left forward-left, d/Right forward-right, "
        "s/Down/space stop, q quit")
NAN_SCORES = [float("nan")] * Action.NUM_ACTIONS

PARAMS = (
    Param("rate", 10.0, "Hz at which the action in force is repeated", low=0.0,
          low_exclusive=True),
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
    def __init__(self, terminal: Terminal) -> None:
        super().__init__("teleop_node")
        rate = declare(self, PARAMS)["rate"]
        self.terminal = terminal
        self.action = Action.STOP
        self.quit = False
        self.pub = self.create_publisher(Action, ri.ACTION, ri.COMMAND_QOS)
        self.create_timer(1.0 / rate, self.publish)
        self.create_timer(0.01, self.poll_keys)
        self.get_logger().info(HELP)

    def poll_keys(self) -> None:
        for command in parse_keys(self.terminal.read()):
            if command == QUIT:
                self.quit = True
                return
            if command != self.action:
                self.get_logger().info(NAMES[command])
            self.action = command
            self.publish()

    def publish(self, action: int | None = None) -> None:
        msg = Action(action=self.action if action is None else action, scores=NAN_SCORES,
                     model_version=0, source=Action.SOURCE_TELEOP,
                     reason=Action.REASON_COMMANDED)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub.publish(msg)


def main(args=None) -> int:
    fd = sys.stdin.fileno()
    if not os.isatty(fd):
        print("teleop_node: stdin is not a terminal; run it in a terminal to drive with the "
              "keyboard (ros2 run navhd teleop_node)", file=sys.stderr)
        return 2
    rclpy.init(args=args)
    node = None
    status = 0
    try:
        with Terminal(fd) as terminal:
            node = TeleopNode(terminal)
            while rclpy.ok() and not node.quit:
                rclpy.spin_once(node, timeout_sec=0.05)
            if rclpy.ok():  # leave the robot standing, not driving (SIGTERM: too late for that)
                node.publish(Action.STOP)
                time.sleep(0.2)  # let the reliable STOP reach its subscribers before we vanish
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
