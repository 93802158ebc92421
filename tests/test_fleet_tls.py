"""The fleet over mutual TLS and the router's ACL (issue 12, the scale-out gap).

One set from `navhd keys zenoh --fleet-actors actor0,actor1` carries the robot link and the
fleet: the launcher runs a router, a learner and two actor processes on their own rendered
configs (real TLS, real passwords, a router-mode Python session, or zenohd when NAVHD_ZENOHD
names one). Actors' transitions reach the learner and they take its signed models; an actor
putting on another actor's keys, the viewer and the bridge putting on an actor's keys, and
sessions without a valid certificate get nothing into the learner.

A refused put has no arrival to wait for, so each forger then does one thing it is allowed on
the same path: a sample put after a refused one on one session, through one router to one
subscriber, arrives after it, so once the allowed one is counted a forged one that passed
would have been counted first. The control at the end shows the same forged put arriving
through a router whose ACL allows it: what stops it here is the router, not the client.
"""

from __future__ import annotations

import json
import os
import stat
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from cryptography import x509
from cryptography.x509.oid import NameOID
from navhd_bringup.fleet.launch import LEARNER, Fleet, FleetPlan, free_port
from waiting import resend_until, wait_for

from navhd.fleet import keys
from navhd.fleet.codec import encode_model_update, encode_transitions
from navhd.fleet.session import make_config, open_session
from navhd.fleet.stats import read_json
from navhd.learn.data import TransitionArrays
from navhd.security import zenoh_tls as zt
from navhd.security.signing import generate_keypair

TEMPLATES = Path(__file__).resolve().parents[1] / "bringup" / "zenoh"
ACTORS = ("actor0", "actor1")  # the launcher's names for two actors
START_S = 240.0  # cold starts import torch: tens of seconds each on a busy 2-core machine
ARRIVE_S = 30.0
FORGED = "forged"  # the incarnation of every forged Transition


@pytest.fixture(scope="module")
def link(tmp_path_factory) -> zt.ZenohLink:
    return zt.make_zenoh_link(tmp_path_factory.mktemp("zenoh"), TEMPLATES, port=free_port(),
                              fleet_actors=ACTORS)


def config_of(link: zt.ZenohLink, name: str):
    return make_config(config_file=str(link.configs[name]))


# --- the rendered set ----------------------------------------------------------------------


def test_each_fleet_identity_has_its_own_certificate_password_and_owner_only_config(link):
    ca = x509.load_pem_x509_certificate(link.ca.cert.read_bytes())
    users = dict(line.split(":", 1) for line in link.users_file.read_text().splitlines())
    for name in (zt.LEARNER, *ACTORS):
        cert = x509.load_pem_x509_certificate(link.credentials[name].cert.read_bytes())
        cert.verify_directly_issued_by(ca)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        for secret in (link.credentials[name].key, link.configs[name]):
            assert stat.S_IMODE(os.stat(secret).st_mode) == 0o600, secret
        conf = config_of(link, name)
        assert json.loads(conf.get_json("transport/link/protocols")) == ["tls"]
        assert json.loads(conf.get_json("transport/link/tls/enable_mtls")) is True
        auth = json.loads(conf.get_json("transport/auth/usrpwd"))
        assert (auth["user"], auth["password"]) == (name, users[name]) == (
            name, link.passwords[name])
    assert set(users) == {*zt.CLIENTS, zt.LEARNER, *ACTORS}
    assert len(set(users.values())) == len(users)


def test_the_acl_gives_each_actor_its_own_keys_and_the_robot_link_none_of_them(link):
    zenoh = pytest.importorskip("zenoh")
    acl = json.loads(config_of(link, "router").get_json("access_control"))
    rules = {r["id"]: r for r in acl["rules"]}
    by_subject: dict[str, list[dict]] = {}
    for policy in acl["policies"]:
        for subject in policy["subjects"]:
            by_subject.setdefault(subject, []).extend(rules[r] for r in policy["rules"])

    def may(subject: str, message: str, flow: str, key: str) -> bool:
        """zenoh's decision for one message: a matching deny wins, then a matching allow."""
        matching = [r for r in by_subject.get(subject, [])
                    if message in r["messages"] and flow in r["flows"]
                    and any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key))
                            for k in r["key_exprs"])]
        return bool(matching) and all(r["permission"] == "allow" for r in matching)

    for me, other in (ACTORS, ACTORS[::-1]):
        assert may(me, "put", "ingress", keys.transition_key(me))
        assert may(me, "put", "ingress", keys.telemetry_key(me))
        assert not may(me, "put", "ingress", keys.transition_key(other))
        assert not may(me, "put", "ingress", keys.telemetry_key(other))
        assert not may(me, "put", "ingress", keys.MODEL_UPDATE)
        assert may(me, "query", "ingress", keys.MODEL_UPDATE)
        assert may(zt.LEARNER, "put", "egress", keys.transition_key(me))
    assert may(zt.LEARNER, "put", "ingress", keys.MODEL_UPDATE)
    assert not may(zt.LEARNER, "put", "ingress", keys.transition_key("actor0"))
    assert not may(zt.LEARNER, "put", "egress", "navhd/microbot/telemetry")  # a robot's
    for robot_link in zt.CLIENTS:  # --robot *: the bridge's data keys cover navhd/*/telemetry
        for key in (keys.telemetry_key("actor0"), keys.transition_key("actor1"),
                    keys.MODEL_UPDATE):
            assert not may(robot_link, "put", "ingress", key), (robot_link, key)
    assert may("bridge", "put", "ingress", "navhd/microbot/telemetry")  # the link still works


def test_names_that_would_take_another_identity_or_file_are_refused(tmp_path):
    for bad in (["operator"], ["learner"], ["router"], ["fleet"], ["a/b"], ["a0", "a0"]):
        with pytest.raises(ValueError):
            zt.make_zenoh_link(tmp_path / "x", TEMPLATES, fleet_actors=bad)
    with pytest.raises(ValueError, match="robot"):
        zt.make_zenoh_link(tmp_path / "x", TEMPLATES, robot="a0", fleet_actors=["a0"])
    assert not (tmp_path / "x").exists()  # refused before anything was written


def test_navhd_keys_renders_the_fleet_and_navhd_fleet_names_what_a_set_lacks(tmp_path, capsys):
    from navhd_bringup.cli import main

    out = tmp_path / "set"
    assert main(["keys", "zenoh", "--out", str(out), "--port", str(free_port()),
                 "--fleet-actors", "actor0, actor1"]) == 0
    configs = json.loads(capsys.readouterr().out)["configs"]
    assert set(configs) == {zt.ROUTER, *zt.CLIENTS, zt.LEARNER, *ACTORS}
    # three actors wanted, two in the set: refused before any process starts
    assert main(["fleet", "--tls", str(out), "--actors", "3", "--insecure", "--out",
                 str(tmp_path / "run")]) == 2
    said = capsys.readouterr().out
    assert "actor2.json5" in said and "--fleet-actors actor0,actor1,actor2" in said
    assert not (tmp_path / "run").exists()


# --- the fleet over TLS --------------------------------------------------------------------


@dataclass
class FleetProcess:
    """One of the fleet's processes as waiting.wait_for watches it: its death ends a wait."""

    fleet: Fleet
    name: str

    def alive(self) -> bool:
        return self.fleet.procs[self.name].poll() is None

    @property
    def output(self) -> str:
        return (self.fleet.out / "logs" / f"{self.name}.log").read_text(errors="replace")


@pytest.fixture(scope="module")
def fleet(link, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fleet")
    key, pub = generate_keypair(folder / "keys")
    plan = FleetPlan(
        out=folder / "run", actors=len(ACTORS), num_envs=4, tls=str(link.folder),
        zenohd=os.environ.get("NAVHD_ZENOHD", ""), signing_key=str(key),
        trusted_keys=(str(pub),),
        learner_args=["--learning-starts", "200", "--publish-every", "20",
                      "--stats-period", "0.1"])
    with Fleet(plan) as f:  # stops every process on the way out, whatever happened
        assert f.endpoint == link.endpoint
        f.start()
        yield f


def _stats(fleet: Fleet, name: str) -> dict:
    return read_json(fleet.stats_path(name)) or {}


def _running(fleet: Fleet) -> list[FleetProcess]:
    """Every actor heard by the learner and running its signed model."""
    procs = [FleetProcess(fleet, n) for n in fleet.procs]

    def every_actor_heard() -> bool:
        actors = _stats(fleet, LEARNER).get("inbox", {}).get("actors", {})
        return all(actors.get(n, {}).get("received", 0) > 0 for n in ACTORS)

    wait_for(every_actor_heard, START_S, "every actor's Transitions at the learner", procs, 0.1)
    wait_for(lambda: all(_stats(fleet, n).get("model_version", 0) >= 1 for n in ACTORS),
             START_S, "the learner's signed model at every actor", procs, 0.1)
    # each process snapshots its stats every 0.1 s: an actor's file can show the model before
    # the learner's shows it published, so the learner's count is waited on too
    wait_for(lambda: _stats(fleet, LEARNER).get("published", 0) >= 1, ARRIVE_S,
             "the learner's stats counting its publish", procs, 0.1)
    return procs


@pytest.mark.slow
def test_a_fleet_over_mutual_tls_feeds_the_learner_and_takes_its_signed_models(fleet):
    _running(fleet)
    learner = _stats(fleet, LEARNER)
    assert learner["published"] >= 1 and learner["inbox"]["undecodable"] == 0
    assert set(learner["inbox"]["actors"]) == set(ACTORS)
    for name in ACTORS:
        a = _stats(fleet, name)
        assert a["refused"] == {} and a["models_accepted"] >= 1, a
        assert a["gate"] != "unsigned"
    wait_for(lambda: set(_stats(fleet, LEARNER)["telemetry"]) == set(ACTORS), 30,
             "every actor's telemetry at the learner", [FleetProcess(fleet, LEARNER)], 0.1)


def _forged_transitions(n: int = 5) -> list[bytes]:
    rng = np.random.default_rng(12)
    obs = rng.random((n, 8), dtype=np.float32)
    batch = TransitionArrays(obs, rng.integers(0, 4, n), np.full(n, 100.0, np.float32), obs,
                             np.zeros(n, bool), np.zeros(n, bool))
    return encode_transitions(batch, np.arange(n), np.zeros(n, np.int64), np.arange(n),
                              FORGED, time.time_ns())


def _forge(session) -> None:
    """Everything an intruder would put to poison the learner or steer the actors."""
    for payload in _forged_transitions():
        session.put(keys.transition_key("actor0"), payload)
    session.put(keys.telemetry_key("actor0"), b"forged telemetry")  # not CDR: bad_telemetry
    session.put(keys.MODEL_UPDATE, encode_model_update(4_000_000_000, b"x" * 64, 0))


@pytest.mark.slow
def test_forged_puts_by_another_actor_the_viewer_or_the_bridge_never_reach_the_learner(
        fleet, link):
    procs = _running(fleet)
    learner_proc = [p for p in procs if p.name == LEARNER]

    def queries() -> int:
        return int(_stats(fleet, LEARNER).get("queries", 0))

    # actor1's identity on actor0's keys, then a get it may make (the learner answers it)
    forger = open_session(config_of(link, "actor1"))
    try:
        asked = queries()
        _forge(forger)
        replies = [r.ok for r in forger.get(keys.MODEL_UPDATE, timeout=ARRIVE_S)]
        assert any(r is not None for r in replies), "actor1's own get went unanswered"
        wait_for(lambda: queries() > asked, ARRIVE_S, "actor1's get at the learner",
                 learner_proc)
    finally:
        forger.close()

    # the viewer: it may put nothing; its get reaches the learner's queryable (the answer is
    # not let back to it), after the puts
    viewer = open_session(config_of(link, "viewer"))
    try:
        asked = queries()
        _forge(viewer)
        assert [r.ok for r in viewer.get(keys.MODEL_UPDATE, timeout=ARRIVE_S)
                if r.ok is not None] == []
        wait_for(lambda: queries() > asked, ARRIVE_S, "the viewer's get at the learner",
                 learner_proc)
    finally:
        viewer.close()

    # the bridge: with --robot * its robot_data_put covers navhd/*/telemetry, so only the
    # fleet's deny rule keeps it off an actor's; its own telemetry put after it is the marker,
    # seen by an operator (who receives whatever the router lets in under navhd/*/telemetry)
    observer = open_session(config_of(link, "operator"))
    bridge = open_session(config_of(link, "bridge"))
    seen: list[tuple[str, bytes]] = []
    sub = observer.declare_subscriber(
        keys.ALL_TELEMETRY, lambda s: seen.append((str(s.key_expr), s.payload.to_bytes())))
    try:
        def forge_then_mark() -> None:
            bridge.put(keys.telemetry_key("actor0"), b"forged telemetry")
            bridge.put("navhd/microbot/telemetry", b"bridge marker")

        resend_until(forge_then_mark, lambda: (
            "navhd/microbot/telemetry", b"bridge marker") in seen, ARRIVE_S,
            "the bridge's own telemetry at an operator", learner_proc)
        assert b"forged telemetry" not in [p for _, p in seen]
    finally:
        sub.undeclare()
        bridge.close()
        observer.close()

    learner = _stats(fleet, LEARNER)
    inbox = learner["inbox"]
    actor0 = _stats(fleet, "actor0")
    assert set(inbox["actors"]) == set(ACTORS), inbox
    assert inbox["actors"]["actor0"]["rejoins"] == 0, inbox  # no forged stream in actor0's
    assert inbox["actors"]["actor0"]["incarnation"] == actor0["incarnation"]
    assert inbox["undecodable"] == 0 and learner["bad_telemetry"] == 0, learner
    assert set(learner["telemetry"]) <= set(ACTORS)
    for name in ACTORS:  # the unsigned v4e9 never reached an actor to be refused
        a = _stats(fleet, name)
        assert a["refused"] == {} and a["undecodable_updates"] == 0, a


def _refused(config) -> None:
    """zenoh.open(config) must fail, within a deadline (in a thread: a hang fails the test)."""
    result: list[BaseException | None] = []

    def target() -> None:
        try:
            open_session(config, wait_s=0.0).close()
            result.append(None)
        except ConnectionError as exc:
            result.append(exc)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(ARRIVE_S)
    assert result, f"zenoh.open still pending after {ARRIVE_S} s"
    assert isinstance(result[0], ConnectionError), "the router took a session it must refuse"


@pytest.mark.slow
def test_sessions_without_a_valid_certificate_cannot_even_connect(fleet, link, tmp_path):
    _running(fleet)
    password = json.dumps(link.passwords["actor0"])
    no_certificate = config_of(link, "actor0")
    no_certificate.insert_json5("transport/link/tls/enable_mtls", "false")
    _refused(no_certificate)
    # our CA's name and actor0's CN and password, but another CA's signature
    ca_key, ca_cert = zt.make_ca(zt.CA_NAME)
    key, cert = zt.make_leaf(ca_key, ca_cert, "actor0")
    forged = config_of(link, "actor0")
    forged.insert_json5("transport/link/tls/connect_certificate",
                        json.dumps(str(zt.write_certificate(tmp_path / "a0.pem", cert))))
    forged.insert_json5("transport/link/tls/connect_private_key",
                        json.dumps(str(zt.write_private_key(tmp_path / "a0.key", key))))
    forged.insert_json5("transport/auth/usrpwd/password", password)
    _refused(forged)
    assert set(_stats(fleet, LEARNER)["inbox"]["actors"]) == set(ACTORS)


def test_control_the_same_forged_put_passes_a_router_whose_acl_allows_it(link):
    """The refusals above mean something only if actor1's put on actor0's key leaves actor1's
    host: a router whose ACL gives actor1 actor0's put rule too lets it through."""
    import zenoh

    endpoint = f"tls/127.0.0.1:{free_port()}"
    conf = config_of(link, "router")
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    policies = json.loads(conf.get_json("access_control/policies"))
    next(p for p in policies if p["id"] == "fleet_actor1")["rules"].append("fleet_put_actor0")
    conf.insert_json5("access_control/policies", json.dumps(policies))

    def client(name: str):
        c = config_of(link, name)
        c.insert_json5("connect/endpoints", json.dumps([endpoint]))
        return zenoh.open(c)

    router = zenoh.open(conf)
    learner, forger = client(zt.LEARNER), client("actor1")
    got: list[bytes] = []
    try:
        sub = learner.declare_subscriber(keys.ALL_TRANSITIONS,
                                         lambda s: got.append(s.payload.to_bytes()))
        forged = _forged_transitions(1)[0]
        resend_until(lambda: forger.put(keys.transition_key("actor0"), forged),
                     lambda: forged in got, ARRIVE_S, "the forged put, allowed")
        sub.undeclare()
    finally:
        for session in (forger, learner, router):
            session.close()
