"""Test harness for ROS graphs: nodes in their own processes, a listener in the test process."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from pathlib import Path

from ament_index_python.packages import get_package_prefix
from waiting import wait_for

NAMESPACE = "/navhd_test"
KILL_WAIT_S = 30.0


def node_command(
    package: str, executable: str, params: dict | None = None, namespace: str = NAMESPACE
) -> list[str]:
    """The command `ros2 run package executable --ros-args ...` would run."""
    cmd = [
        str(Path(get_package_prefix(package)) / "lib" / package / executable),
        "--ros-args",
        "-r",
        f"__ns:={namespace}",
    ]
    for k, v in (params or {}).items():
        if isinstance(v, bool):
            v = str(v).lower()
        elif isinstance(v, list):
            v = "[" + ",".join(f"'{x}'" if isinstance(x, str) else str(x) for x in v) + "]"
        cmd += ["-p", f"{k}:={v}"]
    return cmd


class Process:
    """A command in a subprocess (its own session); its output lines are kept, as they come, for
    waits (`wait_for(lambda: "up" in p.output, ...)`), assertions and failure messages."""

    def __init__(self, cmd: list[str], name: str | None = None, **popen) -> None:
        self.name = name or Path(cmd[0]).name
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            start_new_session=True,
            **popen,
        )
        self._pump = threading.Thread(target=self._read, daemon=True)
        self._pump.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT (Ctrl-C) to its process group, SIGKILL if that is not enough; the exit code."""
        if self.alive():
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                try:
                    # A killed process is gone in milliseconds; in a 2026-12-17 fresh-clone run
                    # a bridge_node was not within 5 s (cause unknown): wait longer, say why.
                    self.proc.wait(KILL_WAIT_S)
                except subprocess.TimeoutExpired:
                    from navhd_bringup.runner import process_state

                    raise AssertionError(f"{self.name} outlived SIGKILL by {KILL_WAIT_S} s: "
                                         f"{process_state(self.proc.pid)}") from None
        self._pump.join(2)
        return self.proc.returncode


class NodeProcess(Process):
    """One node in a subprocess, started as `ros2 run package executable` would start it."""

    def __init__(
        self, package: str, executable: str, params: dict | None = None, namespace: str = NAMESPACE
    ) -> None:
        super().__init__(node_command(package, executable, params, namespace), name=executable)


@contextlib.contextmanager
def nodes(*specs: tuple) -> Iterator[list[NodeProcess]]:
    """Start (package, executable, params) nodes; stop them all afterwards."""
    procs = [NodeProcess(*spec) for spec in specs]
    try:
        yield procs
    finally:
        for p in procs:
            p.stop()


class Listener:
    """An rclpy node in the test process, with its own context, spun in a background thread."""

    def __init__(self, name: str = "navhd_test_listener", namespace: str = NAMESPACE) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node(name, namespace=namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list] = defaultdict(list)
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def subscribe(self, msg_type, topic: str, qos) -> None:
        def keep(msg, topic=topic):
            with self.lock:
                self.received[topic].append((time.monotonic(), msg))

        self.node.create_subscription(msg_type, topic, keep, qos)

    def publisher(self, msg_type, topic: str, qos):
        return self.node.create_publisher(msg_type, topic, qos)

    def messages(self, topic: str) -> list:
        with self.lock:
            return [m for _, m in self.received[topic]]

    def timed(self, topic: str) -> list[tuple[float, object]]:
        with self.lock:
            return list(self.received[topic])

    def wait_for(
        self,
        predicate: Callable[[], object],
        timeout: float,
        what: str,
        procs: list[NodeProcess] = (),
    ):
        """waiting.wait_for (kept here as a method: most tests hold a listener)."""
        return wait_for(predicate, timeout, what, procs)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.node.destroy_node()
        import rclpy

        rclpy.shutdown(context=self.context)


@contextlib.contextmanager
def listener(**kw) -> Iterator[Listener]:
    lst = Listener(**kw)
    try:
        yield lst
    finally:
        lst.close()
