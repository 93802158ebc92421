"""bridge_node under attack, with the REAL firmware image under QEMU: who can change its model.

The firmware reports the model it runs in every Hello (latched on bridge_node/hello) and in its
Telemetry (about once a second); that is what these tests watch, not the bridge's word.

- With the development switch (`allow_unsigned_models`), an anonymous zenoh put of a valid blob
  with a higher version on navhd/<robot>/cmd/model_update is flashed: the old behaviour, shown.
- With `trusted_keys`, the same put unsigned, signed by another key, with a forged signature,
  or a genuine older blob replayed never runs: the firmware keeps its model and the bridge logs
  each cause once; the owner's signed blob goes in (the path works).
- The same over DDS (`model_update`), and with neither keys nor switch (hot swap disabled).
- The bridge with `zenoh_config` = the rendered bridge.json5, a client of a TLS router run by
  this test with router.json5: an operator session receives its telemetry through the router's
  ACL, a viewer's put on cmd/model_update (signed, even) never reaches the bridge, the
  operator's does.
- Start-up: a zenoh_config or trusted_keys that cannot be loaded, or a router that is not
  there, is refused with one line (exit 2); with no zenoh parameters the bridge listens on
  loopback only, without multicast; a flood of undecodable zenoh payloads is counted, its log
  throttled.

Each test starts its own QEMU and bridge_node (no sim_node: the firmware's Hello and Telemetry
say what it runs); every wait is on a condition.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from test_bridge_qemu import ROBOT, fixed_update

pytestmark = [pytest.mark.ros, pytest.mark.slow]
firmware = pytest.mark.firmware

REPO = Path(__file__).resolve().parents[1]
TEMPLATES = REPO / "bringup" / "zenoh"
ROGUE = 4_000_000_000  # a version nothing legitimate will ever top: it would rule for good
FORMAT_FIXED_POINT = 2  # navhd_msgs/ModelUpdate.FORMAT_FIXED_POINT
HELLO = "bridge_node/hello"
NEVER_S = 2.0  # s a refused put is watched for: an allowed one reaches the bridge in ms


@pytest.fixture(scope="module")
def keys(tmp_path_factory) -> dict[str, tuple[object, Path]]:
    """name -> (Signer, public key file): the owner's key, which the bridge trusts, and a
    stranger's."""
    from navhd.security.signing import Signer, generate_keypair

    folder = tmp_path_factory.mktemp("signing")
    out = {}
    for name in ("owner", "stranger"):
        key, pub = generate_keypair(folder, name)
        out[name] = (Signer.from_file(key), pub)
    return out


def signed(version: int, blob: bytes, signer, as_version: int | None = None):
    """A ModelUpdate of `blob` signed as `version`; `as_version` relabels it afterwards (what
    someone without the key can do)."""
    msg = fixed_update(version, blob)
    sig = signer.sign(version, FORMAT_FIXED_POINT, blob)
    msg.key_id, msg.signature = sig.key_id, sig.signature
    if as_version is not None:
        msg.model_version = as_version
    return msg


class Board:
    """QEMU, bridge_node (host-driven) on its UART, this test's listener."""

    def __init__(self, qemu, bridge, lst) -> None:
        from navhd.ros import interface as ri
        from navhd_msgs.msg import Hello, ModelUpdate, Telemetry

        self.qemu, self.bridge, self.lst = qemu, bridge, lst
        self.procs = [bridge]
        lst.subscribe(Telemetry, ri.TELEMETRY, ri.STATUS_QOS)
        lst.subscribe(Hello, HELLO, ri.LATCHED_QOS)
        self.updates = lst.publisher(ModelUpdate, ri.MODEL_UPDATE, ri.LATCHED_QOS)

    def wait_for(self, predicate: Callable[[], object], timeout: float, what: str):
        return self.lst.wait_for(predicate, timeout, what, self.procs)

    def reported(self, after: float = -1.0) -> list[int]:
        """Every model version the firmware reported (Hello and Telemetry), in order heard."""
        from navhd.ros import interface as ri

        heard = self.lst.timed(ri.TELEMETRY) + self.lst.timed(HELLO)
        return [m.model_version for t, m in sorted(heard, key=lambda x: x[0]) if t > after]

    def wait_running(self, version: int, timeout: float = 30.0) -> None:
        """The firmware's Hello says `version`, and so does a Telemetry heard after it."""
        from navhd.ros import interface as ri

        def running() -> bool:
            hellos = self.lst.timed(HELLO)
            if not hellos or hellos[-1][1].model_version != version:
                return False
            t_hello = hellos[-1][0]
            return any(t > t_hello and m.model_version == version
                       for t, m in self.lst.timed(ri.TELEMETRY))

        self.wait_for(running, timeout, f"the firmware reporting model v{version}")

    def refusals(self, cause: str) -> list[str]:
        return [line for line in self.bridge.lines
                if "refusing model update" in line and f"({cause})" in line]

    def wait_refusal(self, cause: str, timeout: float = 15.0) -> None:
        self.wait_for(lambda: self.refusals(cause), timeout, f"a refusal ({cause}) logged")


@contextlib.contextmanager
def board(image: Path, **params) -> Iterator[Board]:
    """QEMU + bridge_node with `params`; yields once the firmware reported model v1."""
    from qemu_board import Qemu
    from rosgraph import listener, nodes

    qemu = Qemu(image).start()
    # Link deadlines wider than the defaults (2.5 s silence, 2 s handshake): these tests are
    # about which model updates reach the firmware, not about link timing (test_bridge.py and
    # test_bridge_qemu.py test that). Under a CPU hog beside two test workers QEMU's guest went
    # quiet for 2.5 s at times (its Telemetry is 1 Hz), the link flapped, and transfers were
    # cut (three runs of 2026-12-16).
    bridge = {"port": qemu.url, "mode": "host_driven", "num_sensors": 8, "reconnect_max": 0.5,
              "silence_timeout": 6.0, "handshake_timeout": 4.0, **params}
    try:
        with nodes(("navhd", "bridge_node", bridge)) as procs, listener() as lst:
            b = Board(qemu, procs[0], lst)
            b.wait_running(1, timeout=40)
            yield b
    finally:
        qemu.stop()


@contextlib.contextmanager
def tapped_board(image: Path, **params) -> Iterator[tuple[Board, object]]:
    """board() whose bridge listens on a loopback zenoh port, plus an anonymous zenoh peer (the
    tap) connected to it: anyone who can reach that port."""
    from qemu_board import free_port
    from zenoh_tap import ZenohTap

    zport = free_port()
    with board(image, zenoh_mode="peer", zenoh_listen=[f"tcp/127.0.0.1:{zport}"],
               **params) as b:
        tap = ZenohTap(f"tcp/127.0.0.1:{zport}", ROBOT)
        try:
            b.wait_for(lambda: tap.samples, 15, "the bridge's samples on zenoh")
            yield b, tap
        finally:
            tap.close()


def put_until(tap, msg, done: Callable[[], object], what: str, b: Board):
    """Put `msg` on cmd/model_update until `done()`: the first puts may precede the moment the
    tap's publisher learns of the bridge's subscription, and are then dropped by zenoh."""
    from waiting import resend_until

    return resend_until(lambda: tap.put(tap.keys.cmd_model_update, msg), done, 20, what,
                        b.procs, period=2.0)


# --- zenoh: the rogue blob ---------------------------------------------------------------------
@firmware
def test_with_the_development_switch_an_anonymous_zenoh_put_replaces_the_model(
        firmware_image, exported):
    """The old behaviour: nothing but a CRC and a higher version stand between anyone who can
    reach the bridge's zenoh port and the robot's model."""
    rogue = fixed_update(ROGUE, exported(ROGUE))
    with tapped_board(firmware_image, allow_unsigned_models=True) as (b, tap):
        assert "allow_unsigned_models is ON" in b.bridge.output
        put_until(tap, rogue, lambda: ROGUE in b.reported(), "the firmware running the rogue",
                  b)
        b.wait_running(ROGUE)
        assert "updates: UNSIGNED (development switch)" in b.bridge.output


@firmware
def test_with_trusted_keys_rogue_zenoh_puts_never_run_and_the_owners_blob_does(
        firmware_image, exported, keys):
    owner, owner_pub = keys["owner"]
    stranger, _ = keys["stranger"]
    rogue_blob, blob2, blob3 = exported(ROGUE), exported(2), exported(3)
    with tapped_board(firmware_image, trusted_keys=[str(owner_pub)]) as (b, tap):
        out = b.bridge.output
        assert "allow_unsigned_models is ON" not in out and "hot swap disabled" not in out
        assert "updates: signed by 1 trusted key(s)" in out
        key = tap.keys.cmd_model_update

        # Unsigned, then signed by a key the bridge does not trust, then the owner's v2
        # relabelled with the rogue version: each refused, each cause logged once.
        put_until(tap, fixed_update(ROGUE, rogue_blob), lambda: b.refusals("unsigned"),
                  "the unsigned blob refused", b)
        for _ in range(3):
            tap.put(key, fixed_update(ROGUE, rogue_blob))
            tap.put(key, signed(ROGUE, rogue_blob, stranger))
            tap.put(key, signed(2, blob2, owner, as_version=ROGUE))
        # The owner's v3 goes through. One publisher, one subscriber, reliable: every put above
        # was handled before it.
        tap.put(key, signed(3, blob3, owner))
        b.wait_running(3)

        # A genuine blob of the owner's, older than the running one, replayed: a downgrade.
        for _ in range(3):
            tap.put(key, signed(2, blob2, owner))
        tap.z.put(key, b"end of the replays")  # its log line says the replays were handled
        b.wait_for(lambda: "not a CDR ModelUpdate" in b.bridge.output, 15,
                   "the end-of-replays marker")
        t_marker = time.monotonic()
        b.wait_for(lambda: b.reported(after=t_marker), 10, "telemetry after the replays")
        causes = ("unsigned", "unknown key", "bad signature", "not newer")
        counts = {c: len(b.refusals(c)) for c in causes}
        assert counts == dict.fromkeys(causes, 1), "\n".join(b.bridge.lines)
        assert set(b.reported()) == {1, 3}, b.reported()
        assert b.reported()[-1] == 3


# --- DDS: the rogue ModelUpdate ----------------------------------------------------------------
@firmware
def test_with_trusted_keys_a_rogue_dds_model_update_is_refused(firmware_image, exported, keys):
    owner, owner_pub = keys["owner"]
    stranger, _ = keys["stranger"]
    with board(firmware_image, trusted_keys=[str(owner_pub)], zenoh_mode="off") as b:
        # latched and reliable: each published once, the next after the bridge answered
        b.updates.publish(fixed_update(ROGUE, exported(ROGUE)))
        b.wait_refusal("unsigned")
        b.updates.publish(signed(ROGUE, exported(ROGUE), stranger))
        b.wait_refusal("unknown key")
        assert set(b.reported()) == {1}
        b.updates.publish(signed(2, exported(2), owner))
        b.wait_running(2)
        assert set(b.reported()) == {1, 2}
        assert "refusing model update v4000000000 from model_update (unsigned)" in (
            b.bridge.output)


@firmware
def test_without_keys_or_the_switch_no_update_reaches_the_firmware(firmware_image, exported,
                                                                   keys):
    """Hot swap disabled: signed or not, over DDS or zenoh, the firmware keeps v1; the cause is
    logged once (the zenoh puts after the DDS one are counted: a marker after them on the same
    key, reliable and in order, says they were handled)."""
    from navhd_msgs.msg import ModelUpdate

    owner, _ = keys["owner"]
    with tapped_board(firmware_image) as (b, tap):
        assert "no trusted_keys: model updates for the firmware are refused" in b.bridge.output
        assert "updates: hot swap disabled" in b.bridge.output
        b.updates.publish(signed(2, exported(2), owner))
        b.wait_refusal("no trusted keys")
        assert "model update v2 from model_update (no trusted keys)" in b.bridge.output
        key = tap.keys.cmd_model_update
        put_until(tap, ModelUpdate(model_version=9, format=ModelUpdate.FORMAT_CHECKPOINT),
                  lambda: "not for the firmware" in b.bridge.output, "the zenoh path", b)
        tap.put(key, fixed_update(ROGUE, exported(ROGUE)))
        tap.put(key, signed(3, exported(3), owner))
        tap.z.put(key, b"marker")
        b.wait_for(lambda: "not a CDR ModelUpdate" in b.bridge.output, 15, "the marker")
        t_marker = time.monotonic()
        b.wait_for(lambda: b.reported(after=t_marker), 10, "telemetry after it")
        assert len(b.refusals("no trusted keys")) == 1
        assert set(b.reported()) == {1}


# --- the secured zenoh link --------------------------------------------------------------------
def never(predicate: Callable[[], object], seconds: float) -> None:
    """`predicate` stays false for `seconds` (what a refused message looks like)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        assert not predicate()
        time.sleep(0.02)


class Inbox:
    """One zenoh subscriber's samples (key, payload, arrival time)."""

    def __init__(self) -> None:
        self.samples: list[tuple[str, bytes, float]] = []

    def __call__(self, sample) -> None:
        self.samples.append((str(sample.key_expr), sample.payload.to_bytes(), time.monotonic()))

    def decoded(self, key: str, msg_type) -> list:
        from rclpy.serialization import deserialize_message

        return [deserialize_message(p, msg_type) for k, p, _ in list(self.samples) if k == key]


@firmware
def test_through_the_secured_router_the_operator_reads_and_commands_the_viewer_cannot(
        firmware_image, exported, keys, tmp_path):
    import zenoh
    from qemu_board import free_port
    from waiting import resend_until

    from navhd.bridge import KeySpace
    from navhd.security.zenoh_tls import make_zenoh_link
    from navhd_msgs.msg import Hello, Telemetry

    owner, owner_pub = keys["owner"]
    link = make_zenoh_link(tmp_path / "zenoh", TEMPLATES, port=free_port(), robot=ROBOT)
    keys_of = KeySpace(ROBOT)
    router = zenoh.open(zenoh.Config.from_file(str(link.configs["router"])))
    sessions = [router]
    try:
        with board(firmware_image, zenoh_config=str(link.configs["bridge"]),
                   trusted_keys=[str(owner_pub)]) as b:
            assert f"zenoh from {link.configs['bridge']} (mode client" in b.bridge.output
            operator = zenoh.open(zenoh.Config.from_file(str(link.configs["operator"])))
            sessions.append(operator)
            viewer = zenoh.open(zenoh.Config.from_file(str(link.configs["viewer"])))
            sessions.append(viewer)
            op_inbox = Inbox()
            sub = operator.declare_subscriber(keys_of.all, op_inbox)
            # The mirror works through the router: the firmware's telemetry reaches the operator.
            b.wait_for(lambda: [t for t in op_inbox.decoded(keys_of.telemetry, Telemetry)
                                if t.model_version == 1], 20, "telemetry at the operator")
            # The operator's put reaches the bridge (its subscription is known at the router).
            resend_until(lambda: operator.put(keys_of.cmd_model_update, b"operator probe"),
                         lambda: "not a CDR ModelUpdate" in b.bridge.output, 20,
                         "the operator's probe at the bridge", b.procs, period=1.0)
            # The viewer puts a blob the bridge would take (signed by the owner, newer): the
            # router's ACL drops it. Samples of two sessions have no common order, so this is
            # watched for a while on its own (an allowed put crosses the router in ms), and
            # again until the operator's v3 runs and is reported.
            from rclpy.serialization import serialize_message

            for _ in range(5):
                viewer.put(keys_of.cmd_model_update,
                           serialize_message(signed(2, exported(2), owner)))
            never(lambda: "model update v2 " in b.bridge.output, NEVER_S)
            operator.put(keys_of.cmd_model_update,
                         serialize_message(signed(3, exported(3), owner)))
            b.wait_running(3)
            b.wait_for(lambda: [h for h in op_inbox.decoded(keys_of.hello, Hello)
                                if h.model_version == 3], 10, "the Hello of v3 at the operator")
            assert 2 not in b.reported(), b.reported()
            assert "model update v2 " not in b.bridge.output, b.bridge.output
            sub.undeclare()
    finally:
        for session in reversed(sessions):
            session.close()


# --- start-up ----------------------------------------------------------------------------------
def refused_at_start(tmp_path: Path, **params) -> str:
    """bridge_node with `params` (no firmware behind its port) must exit 2 with one error line;
    returns its output."""
    from qemu_board import free_port
    from rosgraph import NodeProcess
    from waiting import wait_for

    proc = NodeProcess("navhd", "bridge_node",
                       {"port": f"socket://127.0.0.1:{free_port()}", **params})
    try:
        wait_for(lambda: not proc.alive(), 60, "bridge_node to refuse its parameters")
    finally:
        proc.stop()
    assert proc.proc.returncode == 2, proc.output
    assert "Traceback" not in proc.output
    return proc.output


def test_a_zenoh_config_or_key_that_cannot_be_loaded_is_refused_at_start(tmp_path):
    out = refused_at_start(tmp_path, zenoh_config=str(tmp_path / "missing.json5"))
    assert "error: bridge_node: parameter 'zenoh_config':" in out
    assert "missing.json5: zenoh cannot load it as a config" in out
    bad = tmp_path / "bad.json5"
    bad.write_text('{ mode: "client", connect: { endpoints: ["tls/127.0.0.1:1"] }, typo: 1 }')
    out = refused_at_start(tmp_path, zenoh_config=str(bad))
    assert "unknown field `typo`" in out
    out = refused_at_start(tmp_path, trusted_keys=[str(tmp_path / "nobody.pub")])
    assert "error: bridge_node: parameter 'trusted_keys':" in out
    # A config that loads, for a router that is not there: the session cannot open.
    from qemu_board import free_port

    from navhd.security.zenoh_tls import make_zenoh_link

    link = make_zenoh_link(tmp_path / "zenoh", TEMPLATES, port=free_port(), robot=ROBOT)
    out = refused_at_start(tmp_path, zenoh_config=str(link.configs["bridge"]))
    assert "zenoh could not open a session" in out


def test_by_default_zenoh_listens_on_loopback_only_and_does_not_scout(tmp_path):
    """zenoh 1.10's own default would listen on tcp/[::]:0 (every interface) and scout by
    multicast on 224.0.0.224:7446; the bridge's defaults: 127.0.0.1 only, no multicast."""
    if shutil.which("ss") is None:
        pytest.skip("ss (iproute2) is not installed")
    from qemu_board import free_port
    from rosgraph import NodeProcess
    from waiting import wait_for

    proc = NodeProcess("navhd", "bridge_node", {"port": f"socket://127.0.0.1:{free_port()}"})

    def sockets(kind: str) -> list[str]:
        out = subprocess.run(["ss", kind, "-pH"], capture_output=True, text=True).stdout
        return [line.split()[3] for line in out.splitlines() if f"pid={proc.proc.pid}," in line]

    try:
        wait_for(lambda: "bridging socket://" in proc.output, 60, "the bridge started", [proc])
        assert "multicast scouting off" in proc.output
        listening = wait_for(lambda: sockets("-ltn"), 10, "the bridge's zenoh listener", [proc])
        assert all(addr.startswith("127.0.0.1:") for addr in listening), listening
        assert not [a for a in sockets("-lun") if a.endswith(":7446")], sockets("-lun")
    finally:
        proc.stop()


def test_a_flood_of_bad_zenoh_payloads_is_counted_and_logged_throttled(tmp_path):
    from qemu_board import free_port
    from rosgraph import NodeProcess
    from waiting import resend_until, wait_for
    from zenoh_tap import ZenohTap

    from navhd_msgs.msg import ModelUpdate

    zport = free_port()
    proc = NodeProcess("navhd", "bridge_node", {
        "port": f"socket://127.0.0.1:{free_port()}", "zenoh_listen": [f"tcp/127.0.0.1:{zport}"]})
    tap = None
    try:
        wait_for(lambda: "bridging socket://" in proc.output, 60, "the bridge started", [proc])
        tap = ZenohTap(f"tcp/127.0.0.1:{zport}", "navhd_test")
        key = tap.keys.cmd_model_update
        t0 = time.monotonic()
        resend_until(lambda: tap.z.put(key, b"\x01"), lambda: "not a CDR" in proc.output, 20,
                     "the first bad payload logged", [proc], period=0.5)
        for i in range(200):
            tap.z.put(key, os.urandom(1 + i % 7))
        # after them, on the same key: a ModelUpdate that is not for the firmware
        tap.put(key, ModelUpdate(model_version=5, format=ModelUpdate.FORMAT_CHECKPOINT))
        wait_for(lambda: "not for the firmware" in proc.output, 20, "the marker", [proc])
        elapsed = time.monotonic() - t0
        lines = [line for line in proc.lines if "not a CDR ModelUpdate" in line]
        assert 1 <= len(lines) <= 1 + elapsed // 5, lines  # BAD_INPUT_LOG_PERIOD = 5 s
        # the count is in the summary line, which comes within a report period of the first
        wait_for(lambda: "bad zenoh payloads" in proc.output, 10, "the summary", [proc])
        assert proc.alive()
    finally:
        if tap is not None:
            tap.close()
        proc.stop()
