"""Every `navhd bringup` scenario, with its bringup/config/<scenario>.yaml exactly as shipped.

Each scenario runs through the same Runner as `navhd bringup SCENARIO`, from the repository root
(the YAMLs name models/navhd_dqn/model.pt relative to it). Only what isolates the run from others
is changed: the namespace (and the DDS domain, tests/conftest.py), the learner's checkpoint folder
(the shipped `runs/online` would resume from an earlier run), and for robot_bridge the serial port,
which is the firmware image under QEMU, and zenoh's multicast scouting (off, as DDS is kept on
this host). Every wait is a condition with a timeout; every node must stay up, do its job, and
exit cleanly when the scenario is stopped.

The YAMLs are also checked statically: each key is a parameter its node declares (`PARAMS`), with
a value of the declared type, so a stale key (ROS ignores undeclared parameters silently) fails.
"""

from __future__ import annotations

import contextlib
import importlib
import selectors
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterator
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest
import yaml
from navhd_bringup.runner import Runner, config_path
from navhd_bringup.scenarios import SCENARIOS, NodeSpec
from waiting import wait_for

from navhd.ros import interface as ri
from navhd_msgs.msg import Action

REPO = Path(__file__).resolve().parents[1]

CLEAN_EXIT = {0, -signal.SIGINT, 128 + signal.SIGINT}
START_TIMEOUT = 120.0  # s for a node to start (torch, cold and on a loaded machine)
# The log line with which each node ends its __init__.
STARTED = {
    "sim_node": "sensors, 5.0 Hz sim rate",
    "policy_node": "model navhd v1 (8 sensors), input range_array",
    "learner_node": "transitions in replay",
    "demonstrator_node": "waiting for sensor_layout",
    "bridge_node": "bridging socket://",
}


# --- static: each YAML key is a declared parameter of its node, of the declared type ----------
def node_params(spec: NodeSpec) -> dict:
    """{name: Param} of the node a spec starts, from its module's PARAMS."""
    (ep,) = [
        e
        for e in entry_points(group="console_scripts", name=spec.executable)
        if e.dist is not None and e.dist.name == spec.package
    ]
    module = importlib.import_module(ep.module)
    assert hasattr(module, "PARAMS"), f"{ep.module} declares no PARAMS (navhd.ros.params)"
    return {p.name: p for p in module.PARAMS}


def shipped_sections(scenario: str) -> dict[str, dict]:
    doc = yaml.safe_load(config_path(scenario).read_text())
    return {key.removeprefix("/**/"): body["ros__parameters"] for key, body in doc.items()}


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_every_yaml_key_is_a_declared_parameter_of_the_right_type(scenario):
    sections = shipped_sections(scenario)
    names = {spec.name for spec in SCENARIOS[scenario]}
    assert set(sections) == names, f"sections for nodes not in the scenario: {set(sections)}"
    for spec in SCENARIOS[scenario]:
        params = node_params(spec)
        values = sections[spec.name] or {}
        unknown = sorted(set(values) - set(params))
        assert not unknown, f"{scenario}.yaml: {spec.name} declares no parameter {unknown}"
        for name, value in values.items():
            params[name].check(value, spec.name)
        for name in ("model", "layout_file"):  # files, relative to the checkout's root
            if values.get(name):
                assert (REPO / values[name]).is_file(), f"{spec.name}.{name}: no {values[name]}"


@pytest.mark.parametrize(
    "spec", sorted({s for specs in SCENARIOS.values() for s in specs}, key=lambda s: s.name),
    ids=lambda s: s.name,
)
def test_every_parameter_default_passes_its_own_check(spec):
    for p in node_params(spec).values():
        if not p.required:
            p.check(None, spec.name)


# --- running them -------------------------------------------------------------------------------
class Log:
    """The runner's output (`[node] line`), kept for waits and failure messages."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self._partial = ""
        self._lock = threading.Lock()

    def write(self, text: str) -> int:
        with self._lock:
            *done, self._partial = (self._partial + text).split("\n")
            self.lines += done
        return len(text)

    def flush(self) -> None:
        pass

    def of(self, node: str) -> list[str]:
        with self._lock:
            return [line for line in self.lines if line.startswith(f"[{node}] ")]

    def tail(self, n: int = 60) -> str:
        with self._lock:
            return "\n".join(self.lines[-n:])


class NodeWatch:
    """A Runner node as `waiting.Watched`: its death ends a wait, its log lines are its output."""

    def __init__(self, node, log: Log) -> None:
        self.node, self.log, self.name = node, log, node.spec.name

    def alive(self) -> bool:
        return self.node.process.poll() is None

    @property
    def output(self) -> str:
        return "\n".join(self.log.of(self.name))


class Scenario:
    """A scenario started by the Runner, a listener in its namespace, and condition waits."""

    def __init__(self, runner: Runner, log: Log, lst) -> None:
        self.runner, self.log, self.lst = runner, log, lst

    def watched(self) -> list[NodeWatch]:
        return [NodeWatch(n, self.log) for n in self.runner.nodes]

    def wait_for(self, what: str, predicate: Callable[[], object], timeout: float) -> None:
        wait_for(predicate, timeout, what, procs=self.watched(), poll=0.05)

    def wait_until_up(self) -> None:
        """Every node has logged the line that ends its __init__ (in the graph is not enough:
        policy_node joins it before loading its checkpoint: 30-47 s on a loaded 2-core machine)."""
        for spec in self.runner.specs:
            self.wait_for(f"{spec.name} started ({STARTED[spec.name]!r})",
                          lambda spec=spec: self.logged(spec.name, STARTED[spec.name]),
                          START_TIMEOUT)

    def logged(self, node: str, text: str) -> bool:
        return any(text in line for line in self.log.of(node))


@contextlib.contextmanager
def run_scenario(
    name: str, subscriptions: list[tuple], overrides: dict | None = None
) -> Iterator[Scenario]:
    """Start `name` as shipped (namespace /navhd_shipped_<name>), listen to `subscriptions`
    ((type, topic, qos)), yield once every node is up; then stop it and check the exits."""
    from rosgraph import listener

    namespace = f"/navhd_shipped_{name}"
    log = Log()
    # A clean exit on SIGINT is what is checked, not its speed: on this 2-core machine, beside
    # the other pytest worker, a bridge_node once took over 5 s to stop (idle: 0.4 s).
    runner = Runner(name, namespace=namespace, overrides=overrides or {}, out=log, grace=20.0)
    with listener(name="navhd_shipped_listener", namespace=namespace) as lst:
        for sub in subscriptions:
            lst.subscribe(*sub)
        runner.start()
        try:
            scenario = Scenario(runner, log, lst)
            scenario.wait_until_up()
            yield scenario
            dead = [w.name for w in scenario.watched() if not w.alive()]
            assert not dead, f"{dead} exited\n{log.tail()}"
        finally:
            runner.stop()
    exits = {n.spec.name: n.returncode for n in runner.nodes}
    assert set(exits.values()) <= CLEAN_EXIT, f"{exits}\n{log.tail()}"
    assert "Traceback" not in "\n".join(log.lines), log.tail(200)


@pytest.fixture
def in_repo(monkeypatch):
    """The nodes inherit the working directory: the YAMLs' relative paths are the checkout's."""
    monkeypatch.chdir(REPO)


def stamp_key(msg) -> tuple[int, int]:
    return msg.header.stamp.sec, msg.header.stamp.nanosec


def answered(actions: list, frames: list) -> list:
    """The actions that answer one of `frames` (the node copies the frame's stamp)."""
    stamps = {stamp_key(f) for f in frames}
    return [a for a in actions if stamp_key(a) in stamps]


def topics():
    from navhd_msgs.msg import ModelUpdate, RangeArray, SensorLayout, Transition

    return {
        "frames": (RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS),
        "layout": (SensorLayout, ri.SENSOR_LAYOUT, ri.LATCHED_QOS),
        "transitions": (Transition, ri.TRANSITION, ri.TRANSITION_QOS),
        "actions": (Action, ri.ACTION, ri.COMMAND_QOS),
        "updates": (ModelUpdate, ri.MODEL_UPDATE, ri.LATCHED_QOS),
    }


@pytest.mark.ros
@pytest.mark.slow
def test_sim(in_repo):
    from sensor_msgs.msg import Range

    t = topics()
    per_sensor = [(Range, ri.range_topic("sonar_front"), ri.SENSOR_QOS),
                  (Range, ri.range_topic("sonar_rear_right"), ri.SENSOR_QOS)]
    with run_scenario("sim", [t["frames"], t["layout"], t["transitions"], *per_sensor]) as s:
        lst = s.lst
        s.wait_for("10 range_array frames", lambda: len(lst.messages(ri.RANGE_ARRAY)) >= 10, 30)
        s.wait_for("10 transitions", lambda: len(lst.messages(ri.TRANSITION)) >= 10, 30)
        s.wait_for("the latched sensor_layout", lambda: lst.messages(ri.SENSOR_LAYOUT), 10)
        for _, topic, _ in per_sensor:  # per_sensor_topics: true
            s.wait_for(f"frames on {topic}", lambda topic=topic: lst.messages(topic), 10)
    layout = lst.messages(ri.SENSOR_LAYOUT)[-1]
    assert len(layout.sensors) == 8
    frames = lst.messages(ri.RANGE_ARRAY)
    assert all(len(f.ranges) == 8 and f.layout_version == layout.version for f in frames)
    steps = [(tr.episode, tr.step) for tr in lst.messages(ri.TRANSITION)]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)  # reliable, in order
    # nobody drives in this scenario: the sim's watchdog keeps the robot stopped
    assert {tr.action for tr in lst.messages(ri.TRANSITION)} == {Action.STOP}


def policy_answers(lst, reason=None) -> list:
    actions = [
        a for a in lst.messages(ri.ACTION)
        if a.source == Action.SOURCE_POLICY and (reason is None or a.reason == reason)
    ]
    return answered(actions, lst.messages(ri.RANGE_ARRAY))


def assert_the_loop_closed(lst, source: int) -> None:
    """The sim stepped with the commanded actions: transitions show them (not only STOP)."""
    sent = {a.action for a in lst.messages(ri.ACTION) if a.source == source}
    moving = {tr.action for tr in lst.messages(ri.TRANSITION)} - {Action.STOP}
    assert moving and moving <= sent, (moving, sent)


@pytest.mark.ros
@pytest.mark.slow
def test_sim_policy(in_repo):
    t = topics()
    with run_scenario("sim_policy", [t["frames"], t["transitions"], t["actions"]]) as s:
        s.wait_for(
            "20 greedy policy actions answering the sim's frames",
            lambda: len(policy_answers(s.lst, Action.REASON_GREEDY)) >= 20, 60,
        )
        s.wait_for("a moving step", lambda: any(
            tr.action != Action.STOP for tr in s.lst.messages(ri.TRANSITION)), 10)
    assert_the_loop_closed(s.lst, Action.SOURCE_POLICY)
    assert all(a.model_version == 1 for a in policy_answers(s.lst))


@pytest.mark.ros
@pytest.mark.slow
def test_sim_demonstrator(in_repo):
    def demonstrations():
        acts = [a for a in s.lst.messages(ri.ACTION) if a.source == Action.SOURCE_DEMONSTRATOR]
        return answered(acts, s.lst.messages(ri.RANGE_ARRAY))

    t = topics()
    with run_scenario("sim_demonstrator", [t["frames"], t["transitions"], t["actions"]]) as s:
        s.wait_for("40 demonstrator actions answering the sim's frames",
                   lambda: len(demonstrations()) >= 40, 60)
        s.wait_for("a moving step", lambda: any(
            tr.action != Action.STOP for tr in s.lst.messages(ri.TRANSITION)), 10)
        assert s.logged("demonstrator_node", "driving with layout v1 (8 sensors)")
    assert all(a.reason == Action.REASON_COMMANDED for a in demonstrations())
    assert_the_loop_closed(s.lst, Action.SOURCE_DEMONSTRATOR)


@pytest.mark.ros
@pytest.mark.slow
def test_sim_policy_learner(in_repo, tmp_path):
    t = topics()
    overrides = {"learner_node": {"out": str(tmp_path / "online")}}
    subs = [t["frames"], t["transitions"], t["actions"], t["updates"]]
    with run_scenario("sim_policy_learner", subs, overrides) as s:
        lst = s.lst
        s.wait_for("policy actions", lambda: len(policy_answers(lst)) >= 20, 60)
        # learning_starts 256 transitions, then publish_every 200 updates at 1 per transition:
        # ~460 steps at 20 Hz (time_scale 4)
        s.wait_for("a ModelUpdate from the learner", lambda: lst.messages(ri.MODEL_UPDATE), 120)
        update = lst.messages(ri.MODEL_UPDATE)[0]
        version = update.model_version
        assert version > 1
        # secure with no manual step: the runner gave the learner the workspace key and the
        # policy its public half, so the update is signed and still hot-swapped
        assert update.key_id and len(update.signature) == 64
        assert s.logged("policy_node", "updates: signed by 1 trusted key(s)")
        s.wait_for(f"policy_node hot-swapping v{version}",
                   lambda: s.logged("policy_node", f"hot-swapped to model v{version}"), 20)
        s.wait_for(f"actions of model v{version}", lambda: any(
            a.model_version == version for a in policy_answers(lst)), 20)
        # its log line follows the publish, and reaches us later than the message does
        s.wait_for(f"learner_node logging v{version}",
                   lambda: s.logged("learner_node", f"published model v{version}"), 10)
        assert (tmp_path / "online" / "model.pt").is_file()
    explored = policy_answers(lst, Action.REASON_EXPLORE)  # epsilon 0.1
    assert 0 < len(explored) < 0.5 * len(policy_answers(lst))


# --- robot_bridge: the firmware under QEMU ---------------------------------------------------
class SonarBoard:
    """The firmware under QEMU plus the sonars its machine lacks, as one serial port.

    QEMU's mps2-an386 has no sonars (firmware/boards/mps2-an386/hal_mps2.c), so its firmware only
    infers on frames sent to it. This relays the link between the bridge (a TCP client, as for
    `socket://` ports) and QEMU's UART and, every 200 ms (the robot's 5 Hz), plays the sensor
    board: one RangeArray frame goes up to the bridge as the firmware sends its sonar frames
    (uptime stamp, layout_version 0) and the same frame down to the firmware, which answers it
    with an Action as it would its own sample. Frames are re-sequenced in both directions, so
    neither side sees a sequence gap.
    """

    PERIOD = 0.2

    def __init__(self, uart_port: int, seed: int = 0) -> None:
        self.uart_port = uart_port
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.rng = np.random.default_rng(seed)
        self.t0 = time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        self.server.settimeout(0.2)
        while not self._stop.is_set():
            try:
                host, _ = self.server.accept()
            except TimeoutError:
                continue
            with host, self._connect_uart() as fw:
                self._relay(host, fw)

    def _connect_uart(self) -> socket.socket:
        deadline = time.monotonic() + 20
        while True:
            try:
                fw = socket.create_connection(("127.0.0.1", self.uart_port), timeout=1)
                fw.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                return fw
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)

    def _frame(self):
        from navhd import wire

        ms = int((time.monotonic() - self.t0) * 1000)
        ranges = self.rng.uniform(0.3, 4.0, size=8)
        ranges[self.rng.random(8) < 0.1] = float("inf")  # no echo, now and then
        return wire.RangeArray(
            header=wire.Stamp(ms // 1000, ms % 1000 * 1_000_000), layout_version=0,
            ranges=[float(r) for r in ranges],
        )

    def _relay(self, host: socket.socket, fw: socket.socket) -> None:
        from navhd import wire

        up, down = wire.FrameDecoder(), wire.FrameDecoder()
        seq = {host: 0, fw: 0}

        def send(sock: socket.socket, fields) -> None:
            sock.sendall(wire.encode_frame(type(fields).TYPE_ID, seq[sock], fields))
            seq[sock] = (seq[sock] + 1) % 256

        sel = selectors.DefaultSelector()
        sel.register(host, selectors.EVENT_READ, (fw, down))  # bridge -> firmware
        sel.register(fw, selectors.EVENT_READ, (host, up))  # firmware -> bridge
        next_sample = time.monotonic() + self.PERIOD
        try:
            while not self._stop.is_set():
                for key, _ in sel.select(timeout=max(0.0, next_sample - time.monotonic())):
                    data = key.fileobj.recv(4096)
                    if not data:
                        return
                    target, decoder = key.data
                    for frame in decoder.feed(data):
                        if isinstance(frame, wire.Frame):
                            send(target, frame.fields)
                if time.monotonic() >= next_sample:
                    next_sample += self.PERIOD
                    sample = self._frame()
                    send(host, sample)  # the "firmware's" sonar frame, then its inference
                    send(fw, sample)
        except OSError:
            return
        finally:
            sel.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.server.close()


@pytest.fixture
def qemu_uart() -> Iterator[int]:
    """The firmware image booted under QEMU (tests/helpers/qemu_board.py); yields its UART's
    TCP port."""
    from qemu_board import Qemu, qemu_image

    with Qemu(qemu_image()) as qemu:
        yield qemu.port


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.firmware
def test_robot_bridge(in_repo, qemu_uart):
    from sensor_msgs.msg import Range

    from navhd.layout import default_layout
    from navhd_msgs.msg import Hello, Telemetry

    board = SonarBoard(qemu_uart)
    overrides = {"bridge_node": {"port": f"socket://127.0.0.1:{board.port}",
                                 "zenoh_multicast_scouting": False}}
    t = topics()
    subs = [t["frames"], t["layout"], t["actions"], (Telemetry, ri.TELEMETRY, ri.STATUS_QOS),
            (Hello, "bridge_node/hello", ri.LATCHED_QOS),
            (Range, ri.range_topic("sonar_front"), ri.SENSOR_QOS)]

    def firmware_answers() -> list:
        acts = [a for a in s.lst.messages(ri.ACTION)
                if a.source == Action.SOURCE_FIRMWARE and a.reason != Action.REASON_STALE]
        return answered(acts, s.lst.messages(ri.RANGE_ARRAY))

    try:
        with run_scenario("robot_bridge", subs, overrides) as s:
            lst = s.lst
            s.wait_for("the bridge's link up", lambda: s.logged("bridge_node", "link up"), 30)
            s.wait_for("the firmware's Hello", lambda: lst.messages("bridge_node/hello"), 10)
            s.wait_for("firmware telemetry", lambda: lst.messages(ri.TELEMETRY), 10)
            s.wait_for("20 mirrored frames", lambda: len(lst.messages(ri.RANGE_ARRAY)) >= 20, 20)
            s.wait_for("20 firmware actions answering them",
                       lambda: len(firmware_answers()) >= 20, 20)
            s.wait_for("20 greedy policy actions answering them",
                       lambda: len(policy_answers(lst, Action.REASON_GREEDY)) >= 20, 20)
            s.wait_for("the layout, latched", lambda: lst.messages(ri.SENSOR_LAYOUT), 10)
            front = ri.range_topic("sonar_front")
            s.wait_for(f"ranges on {front}", lambda: lst.messages(front), 10)
        hello = lst.messages("bridge_node/hello")[-1]
        assert hello.num_sensors == 8 and hello.model_version == 1
        assert lst.messages(ri.TELEMETRY)[-1].model_version == 1
        layout = lst.messages(ri.SENSOR_LAYOUT)[-1]  # bringup/config/microbot_layout.yaml
        assert ri.layout_from_msg(layout).frame_ids == default_layout().frame_ids
        frames = lst.messages(ri.RANGE_ARRAY)
        assert all(len(f.ranges) == 8 and f.layout_version == layout.version for f in frames)
        # The two decisions on the same frames, compared (what the scenario is for): the firmware
        # runs `navhd export` of the same checkpoint in fixed point, which agrees with the float
        # model on ~99% of frames (near-ties apart).
        firmware = {stamp_key(a): a.action for a in firmware_answers()}
        greedy = policy_answers(lst, Action.REASON_GREEDY)
        pairs = [(a.action, firmware[stamp_key(a)]) for a in greedy if stamp_key(a) in firmware]
        assert len(pairs) >= 10
        assert sum(host == fw for host, fw in pairs) >= 0.8 * len(pairs), pairs
    finally:
        board.close()
