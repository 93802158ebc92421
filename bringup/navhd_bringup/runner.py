"""Start a scenario's nodes as separate processes: `ros2 launch` for machines without it.

Each node runs as `<prefix>/lib/<package>/<executable> --ros-args -r __ns:=<ns> -r __node:=<name>
--params-file config/<scenario>.yaml [-p name:=value ...]`, found through the ament index as
`ros2 run` finds it. Their output is forwarded line by line with a `[name]` prefix. On Ctrl-C or
SIGTERM, when `duration` runs out, or when a required node exits, every node gets SIGINT (rclpy's
clean shutdown), then SIGTERM and SIGKILL if it lingers. `duration` counts from the moment every
node has joined the ROS graph, not from process start: importing torch alone can take seconds.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from navhd_bringup.scenarios import SCENARIOS, NodeSpec
from navhd_bringup.security import secure_overrides

CONFIG_DIR = Path(__file__).resolve().parents[1] / "config"
GRACE_S = 5.0  # s after SIGINT, as ros2 launch grants; `Runner.grace` sets another
# After SIGINT's grace, SIGTERM, then SIGKILL. SIGKILL cannot be caught, so its wait is long on
# purpose: the kernel still has to tear a torch process's threads and memory down, and on a
# starved 2-core machine that once took over 2 s (a test saw the policy node unreaped).
ESCALATION = ((signal.SIGTERM, 3.0), (signal.SIGKILL, 15.0))
READY_TIMEOUT_S = 60.0  # past this, a missing node is reported and the duration starts anyway


def process_state(pid: int) -> str:
    """The kernel's view of a process and its threads (state letter and wait channel)."""
    threads = []
    try:
        for tid in sorted(os.listdir(f"/proc/{pid}/task")):
            task = Path(f"/proc/{pid}/task/{tid}")
            try:
                stat = task.joinpath("stat").read_text()
                wchan = task.joinpath("wchan").read_text().strip() or "-"
            except OSError:
                continue
            name = stat[stat.index("(") + 1:stat.rindex(")")]  # zenoh's and DDS's name theirs
            state = stat.rsplit(")", 1)[1].split()[0]
            threads.append(f"{tid}({name}):{state}:{wchan}")
    except OSError as exc:
        return f"unreadable ({exc.strerror})"
    return f"{len(threads)} threads " + " ".join(threads[:16])


def config_path(scenario: str) -> Path:
    """The scenario's parameter file: from the package share (installed) or this checkout."""
    try:
        from ament_index_python.packages import get_package_share_directory

        installed = (
            Path(get_package_share_directory("navhd_bringup")) / "config" / f"{scenario}.yaml"
        )
        if installed.is_file():
            return installed
    except (ImportError, LookupError, OSError):
        pass
    return CONFIG_DIR / f"{scenario}.yaml"


def executable_path(spec: NodeSpec) -> Path:
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix(spec.package)) / "lib" / spec.package / spec.executable
    if not os.access(path, os.X_OK):
        raise FileNotFoundError(f"{spec.package}/{spec.executable}: no executable at {path}")
    return path


def ros_value(value) -> str:
    """A parameter value as `-p name:=value` wants it (YAML)."""
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


@dataclass
class Running:
    spec: NodeSpec
    process: subprocess.Popen
    pump: threading.Thread
    returncode: int | None = None


@dataclass
class Runner:
    """Runs one scenario. `overrides` maps node name -> {parameter: value}."""

    scenario: str
    namespace: str = "/microbot"
    overrides: dict[str, dict] = field(default_factory=dict)
    extra: tuple[NodeSpec, ...] = ()  # nodes added to the scenario's (e.g. a recorder)
    env: dict[str, str] | None = None
    out: object = sys.stdout
    nodes: list[Running] = field(default_factory=list)
    insecure: bool = False  # development switch: unsigned model updates (see security.py)
    grace: float = GRACE_S  # s every node has after SIGINT, before SIGTERM

    def __post_init__(self) -> None:
        if self.scenario not in SCENARIOS:
            raise KeyError(f"unknown scenario {self.scenario!r}; known: {', '.join(SCENARIOS)}")
        self.params_file = config_path(self.scenario)
        if not self.params_file.is_file():
            raise FileNotFoundError(
                f"scenario {self.scenario}: no parameter file {self.params_file}"
            )
        self.defaults = yaml.safe_load(self.params_file.read_text()) or {}
        self._lock = threading.Lock()
        self.security: dict[str, dict] = {}

    def params_of(self, name: str) -> dict:
        """A node's parameters as it will get them: the scenario's YAML, then --set."""
        yaml_params = self.defaults.get(f"/**/{name}", {}).get("ros__parameters", {})
        return {**yaml_params, **self.overrides.get(name, {})}

    def command(self, spec: NodeSpec) -> list[str]:
        cmd = [
            str(executable_path(spec)),
            "--ros-args",
            "-r",
            f"__ns:={self.namespace}",
            "-r",
            f"__node:={spec.name}",
            "--params-file",
            str(self.params_file),
        ]
        defaults = self.defaults.get(f"/**/{spec.name}", {}).get("ros__parameters", {})
        chosen = {**self.security.get(spec.name, {}), **self.overrides.get(spec.name, {})}
        for name, value in chosen.items():
            # ROS parameters are strictly typed: `time_scale=5` must reach a double as 5.0
            if isinstance(defaults.get(name), float) and isinstance(value, int):
                value = float(value)
            cmd += ["-p", f"{name}:={ros_value(value)}"]
        return cmd

    def log(self, name: str, line: str) -> None:
        with self._lock:
            print(f"[{name}] {line}", file=self.out, flush=True)

    @property
    def specs(self) -> tuple[NodeSpec, ...]:
        return SCENARIOS[self.scenario] + tuple(self.extra)

    def start(self) -> None:
        unknown = set(self.overrides) - {s.name for s in self.specs}
        if unknown:
            raise KeyError(f"overrides for nodes not in {self.scenario}: {sorted(unknown)}")
        self.security = secure_overrides([s.name for s in self.specs], self.params_of,
                                         lambda line: self.log("bringup", line), self.insecure)
        for spec in self.specs:
            proc = subprocess.Popen(
                self.command(spec),
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                bufsize=1,
                env=self.env,
                start_new_session=True,
            )
            pump = threading.Thread(target=self._pump, args=(spec.name, proc), daemon=True)
            pump.start()
            self.nodes.append(Running(spec, proc, pump))
            self.log(
                "bringup",
                f"started {spec.package}/{spec.executable} as {spec.name} (pid {proc.pid})",
            )

    def _pump(self, name: str, proc: subprocess.Popen) -> None:
        for line in proc.stdout:
            self.log(name, line.rstrip("\n"))

    def poll(self) -> Running | None:
        """The first required node that has exited, if any."""
        for node in self.nodes:
            if node.returncode is None:
                node.returncode = node.process.poll()
            if node.returncode is not None and node.spec.required:
                return node
        return None

    def stop(self) -> None:
        t0 = time.monotonic()
        for sig, wait in ((signal.SIGINT, self.grace), *ESCALATION):
            alive = [n for n in self.nodes if n.process.poll() is None]
            if not alive:
                break
            if sig != signal.SIGINT:  # a node that outlived the step before: say which, and
                for n in alive:  # what its threads wait on (the evidence for a hang)
                    self.log("bringup", f"{n.spec.name} still running, sending {sig.name}: "
                                        f"{process_state(n.process.pid)}")
            for node in alive:
                try:
                    os.killpg(node.process.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            for node in alive:
                try:
                    node.process.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        for node in self.nodes:
            node.returncode = node.process.poll()
            if node.returncode is None:  # evidence for the next look: what the kernel says
                self.log("bringup", f"{node.spec.name} not reaped after SIGKILL: "
                                    f"{process_state(node.process.pid)}")
            node.pump.join(timeout=2.0)
            self.log("bringup", f"{node.spec.name} exited with {node.returncode}")
        self.log("bringup", f"stopped in {time.monotonic() - t0:.1f} s")

    def wait_until_up(self, stop_requested: threading.Event) -> Running | None:
        """Block until every node is in the ROS graph (or READY_TIMEOUT_S passes, or a stop is
        requested). Returns the required node that died meanwhile, if one did."""
        from navhd_bringup.graph_watch import GraphWatch, join_name

        t0 = time.monotonic()
        with GraphWatch(self.env) as graph:
            while not stop_requested.is_set():
                died = self.poll()
                if died is not None:
                    return died
                # an optional node that already exited will never join: not waited for
                wanted = {
                    join_name(self.namespace, n.spec.name)
                    for n in self.nodes
                    if n.returncode is None
                }
                missing = wanted - graph.present()
                waited = time.monotonic() - t0
                if not missing:
                    self.log("bringup", f"all {len(wanted)} nodes up after {waited:.1f} s")
                    return None
                if waited > READY_TIMEOUT_S:
                    self.log(
                        "bringup",
                        f"not in the ROS graph after {waited:.0f} s: {', '.join(sorted(missing))};"
                        " counting the duration from now",
                    )
                    return None
                time.sleep(0.1)
        return None

    def run(self, duration: float | None = None) -> int:
        """Start, wait for Ctrl-C / SIGTERM / `duration` / a required node's exit, stop all.

        Returns 0 when the scenario ended by request or by duration and every node exited
        cleanly, else 1.
        """
        stop_requested = threading.Event()
        # Our own handlers, as ros2 launch installs: Python's KeyboardInterrupt is not there when
        # the process started with SIGINT ignored (anything run with `&` from a script, such as
        # a background `make test`, and all its children), and Ctrl-C then did nothing.
        previous = {sig: signal.signal(sig, lambda *_: stop_requested.set())
                    for sig in (signal.SIGINT, signal.SIGTERM)}
        died = None
        try:
            try:
                self.start()
            except ValueError as exc:  # a model whose signature does not verify
                self.log("bringup", f"not starting: {exc}")
                return 1
            deadline = None
            if duration is not None:
                died = self.wait_until_up(stop_requested)
                deadline = time.monotonic() + duration
            while not stop_requested.is_set() and died is None:
                died = self.poll()
                if died or (deadline is not None and time.monotonic() >= deadline):
                    break
                time.sleep(0.1)
        finally:
            self.stop()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        if died is not None:
            self.log(
                "bringup",
                f"required node {died.spec.name} exited ({died.returncode}): stopped the scenario",
            )
            return 1
        # SIGINT is rclpy's clean shutdown: -2 / 130 mean interrupted, not failed.
        clean = {0, -signal.SIGINT, 128 + signal.SIGINT}
        return 0 if all(n.returncode in clean for n in self.nodes) else 1


def parse_overrides(items: list[str]) -> dict[str, dict]:
    """['policy_node.model=x.pt', 'sim_node.time_scale=4'] -> {node: {param: value}}."""
    out: dict[str, dict] = {}
    for item in items:
        key, sep, value = item.partition("=")
        node, dot, param = key.partition(".")
        if not sep or not dot or not node or not param:
            raise ValueError(f"expected NODE.PARAM=VALUE, got {item!r}")
        out.setdefault(node, {})[param] = yaml.safe_load(value)
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", choices=sorted(SCENARIOS))
    parser.add_argument("--namespace", default="/microbot")
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        help="s to run once every node is up, then stop everything",
    )
    parser.add_argument(
        "--insecure",
        action="store_true",
        help="development only: accept unsigned model updates (no workspace key)",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="NODE.PARAM=VALUE",
        help="override a node's parameter",
    )
    parser.add_argument(
        "--viz",
        action="store_true",
        help="also start viz_node, the live view for Foxglove (ws://127.0.0.1:VIZ_PORT)",
    )
    parser.add_argument("--viz-port", type=int, default=None, help="its port (default 8765)")


def viz_extra(enabled: bool, port: int | None, overrides: dict[str, dict]) -> tuple:
    """The viz_node spec to add (and its port in `overrides`), printing where to open it."""
    from navhd_bringup.scenarios import VIZ, VIZ_PORT, viz_url

    if not enabled:
        return ()
    port = VIZ_PORT if port is None else port
    overrides.setdefault(VIZ.name, {})["port"] = port
    print(f"live view: open Foxglove, Open connection > Foxglove WebSocket > {viz_url(port)} "
          "(layout: bringup/foxglove/navhd.json)", flush=True)
    return (VIZ,)


def run_from_args(args: argparse.Namespace) -> int:
    overrides = parse_overrides(args.overrides)
    extra = viz_extra(args.viz, args.viz_port, overrides)
    runner = Runner(args.scenario, args.namespace, overrides, extra=extra,
                    insecure=args.insecure)
    return runner.run(args.duration)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bringup", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run_from_args(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
