"""The zenoh link's security with the shipped configs (bringup/zenoh, rendered by
navhd.security.zenoh_tls): real sessions on loopback, one router, multicast scouting off.

Who is refused at the door (no certificate, no password, a wrong password, a certificate from
another CA), and what the ACL lets through once in: the viewer reads the bridge's telemetry but
whatever it puts is dropped, while the operator's put on the same cmd key reaches the bridge.
"""

from __future__ import annotations

import datetime
import json
import os
import socket
import stat
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import serialization
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from navhd.security import zenoh_tls as zt

zenoh = pytest.importorskip("zenoh")

TEMPLATES = Path(__file__).resolve().parents[2] / "bringup" / "zenoh"
ROBOT = "microbot"
CMD = f"navhd/{ROBOT}/cmd/model_update"
TELEMETRY = f"navhd/{ROBOT}/telemetry"
OPEN_LIMIT_S = 10.0  # a refused session must be refused within this, not hang
ARRIVE_S = 10.0  # an allowed sample must arrive within this
# A refused sample must not arrive within this. Samples from two sessions have no common
# order, so "after a later allowed one" proves nothing; an allowed put crosses the loopback
# router in milliseconds, and this is a thousand times that.
NEVER_S = 1.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Inbox:
    """Samples (key, payload) of one subscriber; waits on a condition, with a deadline."""

    def __init__(self) -> None:
        self.samples: list[tuple[str, bytes]] = []
        self._cond = threading.Condition()

    def __call__(self, key: str, payload: bytes) -> None:
        with self._cond:
            self.samples.append((key, payload))
            self._cond.notify_all()

    def on_sample(self, sample) -> None:
        self(str(sample.key_expr), sample.payload.to_bytes())

    def payloads(self, key: str) -> list[bytes]:
        with self._cond:
            return [p for k, p in self.samples if k == key]

    def wait_for(self, predicate: Callable[[], bool], timeout: float = ARRIVE_S) -> bool:
        with self._cond:
            return self._cond.wait_for(predicate, timeout)


def put_until_arrives(put: Callable[[bytes], None], inbox: Inbox, key: str, payload: bytes,
                      timeout: float = ARRIVE_S) -> None:
    """Put again every 50 ms until the sample arrives: a fresh subscription takes a moment to
    reach the router and the publisher, and a put before that is lost by design."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        put(payload)
        if inbox.wait_for(lambda: payload in inbox.payloads(key), 0.05):
            return
    raise AssertionError(f"{payload!r} on {key} did not arrive within {timeout} s")


def never_arrives(inbox: Inbox, key: str, prefix: bytes) -> None:
    """No sample on `key` whose payload starts with `prefix` arrives within NEVER_S."""
    def arrived() -> bool:
        return any(p.startswith(prefix) for p in inbox.payloads(key))

    assert not inbox.wait_for(arrived, NEVER_S), f"a refused {prefix!r} put arrived on {key}"


def open_refused(config) -> str:
    """Open a session that must be refused; returns the error. zenoh.open runs in a thread so
    a hang fails the test after OPEN_LIMIT_S instead of blocking it."""
    result: dict[str, object] = {}

    def target() -> None:
        try:
            result["session"] = zenoh.open(config)
        except Exception as exc:  # zenoh.ZError, or a config error
            result["error"] = exc

    t0 = time.monotonic()
    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(OPEN_LIMIT_S)
    assert not thread.is_alive(), f"zenoh.open still pending after {OPEN_LIMIT_S} s"
    if "session" in result:
        result["session"].close()  # type: ignore[attr-defined]
        pytest.fail("the router accepted a session it should refuse")
    assert time.monotonic() - t0 < OPEN_LIMIT_S
    return str(result["error"])


@pytest.fixture(scope="module")
def link(tmp_path_factory) -> zt.ZenohLink:
    return zt.make_zenoh_link(tmp_path_factory.mktemp("zenoh"), TEMPLATES, port=free_port())


def config_of(link: zt.ZenohLink, name: str):
    return zenoh.Config.from_file(str(link.configs[name]))


@pytest.fixture(scope="module")
def router(link) -> Iterator[object]:
    """A router-mode Python session, or the production router when NAVHD_ZENOHD names a
    zenohd binary (`cargo install zenohd --locked`): same config, same tests."""
    zenohd = os.environ.get("NAVHD_ZENOHD")
    if not zenohd:
        session = zenoh.open(config_of(link, "router"))
        yield session
        session.close()
        return
    log = link.folder / "zenohd.log"
    with open(log, "wb") as out:  # a file, not a pipe nobody drains
        proc = subprocess.Popen([zenohd, "-c", str(link.configs["router"])],
                                stdout=out, stderr=subprocess.STDOUT)
    port = int(link.endpoint.rsplit(":", 1)[1])
    deadline = time.monotonic() + OPEN_LIMIT_S
    while True:  # listening once a TCP connect succeeds
        assert proc.poll() is None, log.read_text()
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            assert time.monotonic() < deadline, "zenohd is not listening"
            time.sleep(0.05)
    yield proc
    proc.terminate()
    proc.wait(10)


@pytest.fixture(scope="module")
def bridge(link, router) -> Iterator[tuple[object, Inbox]]:
    """The bridge identity through the bridge's own ZenohMirror (declared publishers, so the
    ACL's writer-side-filtering rule is exercised), subscribed to the robot's cmd/**."""
    from navhd.bridge.zenoh_mirror import ZenohMirror

    mirror = ZenohMirror(config_of(link, "bridge"))
    inbox = Inbox()
    mirror.subscribe(f"navhd/{ROBOT}/cmd/**", inbox)
    yield mirror, inbox
    mirror.close()


@pytest.fixture(scope="module")
def operator(link, router) -> Iterator[tuple[object, Inbox]]:
    session = zenoh.open(config_of(link, "operator"))
    inbox = Inbox()
    sub = session.declare_subscriber(f"navhd/{ROBOT}/**", inbox.on_sample)
    yield session, inbox
    sub.undeclare()
    session.close()


@pytest.fixture(scope="module")
def viewer(link, router) -> Iterator[tuple[object, Inbox]]:
    session = zenoh.open(config_of(link, "viewer"))
    inbox = Inbox()
    sub = session.declare_subscriber(f"navhd/{ROBOT}/**", inbox.on_sample)
    yield session, inbox
    sub.undeclare()
    session.close()


# --- files ---------------------------------------------------------------------------------


def test_private_keys_and_secrets_are_owner_only_and_certs_chain_to_the_ca(link):
    ca = x509.load_pem_x509_certificate(link.ca.cert.read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    secret_files = [link.ca.key, link.users_file,
                    *(c.key for c in link.credentials.values()),
                    *(link.configs[n] for n in zt.CLIENTS)]
    for path in secret_files:
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o600, path
    assert stat.S_IMODE(os.stat(link.folder).st_mode) == 0o700
    for name, cred in link.credentials.items():
        cert = x509.load_pem_x509_certificate(cred.cert.read_bytes())
        cert.verify_directly_issued_by(ca)  # raises unless the CA signed it
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        usages = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert ExtendedKeyUsageOID.CLIENT_AUTH in usages
        assert cert.not_valid_after_utc <= ca.not_valid_after_utc
    router_cert = x509.load_pem_x509_certificate(link.credentials["router"].cert.read_bytes())
    san = router_cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "localhost" in san.get_values_for_type(x509.DNSName)
    assert [str(a) for a in san.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]


def test_users_file_holds_each_client_with_its_random_password(link):
    lines = link.users_file.read_text().splitlines()
    assert lines == [f"{n}:{link.passwords[n]}" for n in zt.CLIENTS]
    assert len(set(link.passwords.values())) == len(zt.CLIENTS)
    assert all(len(p) >= 32 for p in link.passwords.values())
    for name in zt.CLIENTS:
        auth = json.loads(config_of(link, name).get_json("transport/auth/usrpwd"))
        assert (auth["user"], auth["password"]) == (name, link.passwords[name])


def test_rendered_configs_are_tls_only_loopback_and_without_multicast(link):
    for name in (zt.ROUTER, *zt.CLIENTS):
        text = link.configs[name].read_text()
        assert "${" not in text
        conf = config_of(link, name)
        assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
        assert json.loads(conf.get_json("transport/link/protocols")) == ["tls"]
        tls = json.loads(conf.get_json("transport/link/tls"))
        assert tls["enable_mtls"] is True and tls["root_ca_certificate"] == str(link.ca.cert)
    router = config_of(link, "router")
    assert json.loads(router.get_json("listen/endpoints")) == [link.endpoint]
    assert link.endpoint.startswith("tls/127.0.0.1:")
    acl = json.loads(router.get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"


def test_the_acl_names_every_key_of_the_bridge_key_space(link):
    """The ACL's key lists are written by hand; this keeps them in step with navhd.bridge.keys."""
    from navhd.bridge.keys import KeySpace

    keys = KeySpace(ROBOT)
    rules = {r["id"]: r["key_exprs"] for r in json.loads(
        config_of(link, "router").get_json("access_control/rules"))}

    def allowed(rule: str, key: str) -> bool:
        return any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in rules[rule])

    # Every key KeySpace names, so a key added there without a rule here fails this test.
    names = [n for n, v in vars(KeySpace).items() if isinstance(v, property)
             and n not in ("prefix", "all")]
    data = [getattr(keys, n) for n in names if not n.startswith("cmd_")]
    cmds = [getattr(keys, n) for n in names if n.startswith("cmd_")]
    assert len(data) >= 6 and len(cmds) >= 3, names
    for key in data:
        assert allowed("robot_data_put", key) and allowed("robot_data_receive", key), key
        assert not allowed("cmd_put", key), key
    for key in cmds:
        assert allowed("cmd_put", key) and allowed("cmd_receive", key), key
        assert not allowed("robot_data_put", key) and not allowed("robot_data_receive", key)
    assert allowed("read_declare", keys.all)


def test_an_existing_set_is_not_overwritten_and_a_template_hole_is_an_error(link, tmp_path):
    with pytest.raises(FileExistsError):
        zt.make_zenoh_link(link.folder, TEMPLATES)
    with pytest.raises(KeyError):
        zt.render_config('{ connect: { endpoints: ["${endpoint}"] }, x: "${nope}" }',
                         {"endpoint": "tls/127.0.0.1:7447"})
    with pytest.raises(ValueError):
        zt.make_zenoh_link(tmp_path / "bad", TEMPLATES, robot="a/b")


def test_leaf_validity_never_outlasts_the_ca():
    ca_key, ca_cert = zt.make_ca(days=10)
    _, cert = zt.make_leaf(ca_key, ca_cert, "viewer", days=365)
    assert cert.not_valid_after_utc == ca_cert.not_valid_after_utc
    assert cert.not_valid_before_utc < datetime.datetime.now(datetime.UTC)


# --- at the door ---------------------------------------------------------------------------


def test_a_client_with_no_certificate_and_no_credentials_cannot_open_a_session(link, router):
    conf = config_of(link, "viewer")
    for key in ("transport/link/tls/connect_certificate", "transport/link/tls/connect_private_key",
                "transport/auth/usrpwd/user", "transport/auth/usrpwd/password"):
        conf.insert_json5(key, "null")
    conf.insert_json5("transport/link/tls/enable_mtls", "false")
    assert "Unable to connect" in open_refused(conf)


def test_a_certificate_alone_or_a_password_alone_is_not_enough(link, router):
    no_password = config_of(link, "operator")
    no_password.insert_json5("transport/auth/usrpwd/user", "null")
    no_password.insert_json5("transport/auth/usrpwd/password", "null")
    open_refused(no_password)
    no_certificate = config_of(link, "operator")
    no_certificate.insert_json5("transport/link/tls/enable_mtls", "false")
    open_refused(no_certificate)


def test_a_wrong_password_cannot_connect(link, router):
    conf = config_of(link, "operator")
    conf.insert_json5("transport/auth/usrpwd/password", json.dumps("not-the-password"))
    open_refused(conf)


def test_a_certificate_from_another_ca_cannot_connect_even_with_the_right_password(
        link, router, tmp_path):
    ca_key, ca_cert = zt.make_ca("someone else's CA")
    key, cert = zt.make_leaf(ca_key, ca_cert, "bridge")
    zt.write_certificate(tmp_path / "forged.pem", cert)
    zt.write_private_key(tmp_path / "forged.key", key)
    conf = config_of(link, "bridge")
    for field, name in (("connect_certificate", "forged.pem"),
                        ("connect_private_key", "forged.key")):
        conf.insert_json5(f"transport/link/tls/{field}", json.dumps(str(tmp_path / name)))
    open_refused(conf)


def test_a_router_whose_certificate_names_another_host_is_refused_by_the_client(
        link, tmp_path):
    """verify_name_on_connect: a router with a certificate from our CA, but for robot.example,
    is not the router at 127.0.0.1 to a client."""
    ca_key = serialization.load_pem_private_key(link.ca.key.read_bytes(), None)
    ca_cert = x509.load_pem_x509_certificate(link.ca.cert.read_bytes())
    key, cert = zt.make_leaf(ca_key, ca_cert, "router", ["robot.example"])
    zt.write_certificate(tmp_path / "elsewhere.pem", cert)
    zt.write_private_key(tmp_path / "elsewhere.key", key)
    endpoint = f"tls/127.0.0.1:{free_port()}"
    conf = config_of(link, "router")
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    conf.insert_json5("transport/link/tls/listen_certificate",
                      json.dumps(str(tmp_path / "elsewhere.pem")))
    conf.insert_json5("transport/link/tls/listen_private_key",
                      json.dumps(str(tmp_path / "elsewhere.key")))
    elsewhere = zenoh.open(conf)
    try:
        client = config_of(link, "viewer")
        client.insert_json5("connect/endpoints", json.dumps([endpoint]))
        open_refused(client)
    finally:
        elsewhere.close()


# --- through the ACL -----------------------------------------------------------------------


def test_the_viewer_reads_telemetry_but_its_cmd_put_never_reaches_the_bridge(
        bridge, operator, viewer):
    mirror, bridge_inbox = bridge
    op_session, _ = operator
    viewer_session, viewer_inbox = viewer
    # The viewer receives what the bridge puts (through the mirror's declared publisher; the
    # second put goes once the publisher has heard of the viewer's subscription, or not at all).
    for payload in (b"telemetry 1", b"telemetry 2"):
        put_until_arrives(lambda p: mirror.put(TELEMETRY, p), viewer_inbox, TELEMETRY, payload)
    # The path to the bridge's cmd subscriber works: the operator's put arrives.
    put_until_arrives(lambda p: op_session.put(CMD, p), bridge_inbox, CMD, b"operator 1")
    # The subscription is known everywhere now. A plain session.put is not filtered by the
    # client (the control test below), so what drops the viewer's puts is the router.
    for i in range(5):
        viewer_session.put(CMD, f"viewer {i}".encode())
    never_arrives(bridge_inbox, CMD, b"viewer")
    put_until_arrives(lambda p: op_session.put(CMD, p), bridge_inbox, CMD, b"operator 2")


def test_the_viewer_cannot_put_telemetry_either(bridge, operator, viewer):
    mirror, _ = bridge
    _, op_inbox = operator
    viewer_session, _ = viewer
    put_until_arrives(lambda p: mirror.put(TELEMETRY, p), op_inbox, TELEMETRY, b"bridge 1")
    for i in range(5):
        viewer_session.put(TELEMETRY, f"forged {i}".encode())
    never_arrives(op_inbox, TELEMETRY, b"forged")
    put_until_arrives(lambda p: mirror.put(TELEMETRY, p), op_inbox, TELEMETRY, b"bridge 2")


def test_a_certificate_with_another_identitys_password_gets_nothing_through(
        link, bridge, operator):
    """The viewer's certificate with the operator's password matches no ACL subject (a subject
    is CN and user name together), so default deny applies to all it does."""
    _, bridge_inbox = bridge
    op_session, _ = operator
    conf = config_of(link, "viewer")
    conf.insert_json5("transport/auth/usrpwd/user", json.dumps("operator"))
    conf.insert_json5("transport/auth/usrpwd/password", json.dumps(link.passwords["operator"]))
    mixed = zenoh.open(conf)
    try:
        put_until_arrives(lambda p: op_session.put(CMD, p), bridge_inbox, CMD, b"operator 3")
        for i in range(5):
            mixed.put(CMD, f"mixed {i}".encode())
        never_arrives(bridge_inbox, CMD, b"mixed")
    finally:
        mixed.close()


def test_the_routers_admin_space_answers_no_client(operator):
    """zenohd enables its admin space (@/<zid>/router/...) whatever the config says; no ACL rule
    names @/**, so even the operator gets only its own session's local entries."""
    session, _ = operator
    own = f"@/{session.zid()}/"
    replies = list(session.get("@/**", timeout=2.0))
    assert not [str(r.ok.key_expr) for r in replies
                if r.ok is not None and not str(r.ok.key_expr).startswith(own)]


def test_control_the_same_viewer_put_passes_a_router_whose_acl_allows_it(link, tmp_path):
    """The negative tests above mean something only if the viewer's put leaves the viewer:
    a router with cmd_put added to the viewer's policy lets the same plain put through."""
    port = free_port()
    conf = config_of(link, "router")
    conf.insert_json5("listen/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    policies = json.loads(conf.get_json("access_control/policies"))
    next(p for p in policies if p["id"] == "viewer")["rules"].append("cmd_put")
    conf.insert_json5("access_control/policies", json.dumps(policies))

    def client(name: str):
        c = config_of(link, name)
        c.insert_json5("connect/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
        return zenoh.open(c)

    router = zenoh.open(conf)
    bridge, viewer = client("bridge"), client("viewer")
    try:
        inbox = Inbox()
        sub = bridge.declare_subscriber(f"navhd/{ROBOT}/cmd/**", inbox.on_sample)
        put_until_arrives(lambda p: viewer.put(CMD, p), inbox, CMD, b"viewer, allowed")
        sub.undeclare()
    finally:
        for session in (viewer, bridge, router):
            session.close()

