"""The zenoh link's credentials: a CA, one certificate per identity, passwords, rendered configs.

The robot link is a zenoh router (zenohd in production) that every other session connects to
as a client, over mutual TLS and with a user name and password. Each identity is proven twice:
its certificate (common name = identity, issued by our CA) and its password; the router's ACL
names both, so a stolen password without the key, or a key without the password, gets nothing.

    identity   may put                                 may read
    bridge     navhd/<robot>/{range_array, action,     navhd/<robot>/cmd/** (it turns them
               telemetry, hello, bridge/telemetry}     into serial frames)
    operator   navhd/<robot>/cmd/**                    navhd/** (everything)
    viewer     nothing                                 the robot's data keys, not cmd/**

With `fleet_actors` the same router also carries the fleet (docs/FLEET.md), one identity per
actor and one for its learner:

    <actor>    navhd/<actor>/{transition, telemetry}   navhd/fleet/model_update (put, get)
    learner    navhd/fleet/model_update (put, reply)   every actor's transition and telemetry

and no robot-link identity may put anything under an actor's tree or navhd/fleet/ (`fleet_acl`).

`make_zenoh_link(out, templates)` writes all of it into one folder:

    ca.pem, ca.key                  the CA (ca.key is needed only to issue more certificates:
                                    keep it off the robot and the router)
    <name>.pem, <name>.key          router, bridge, operator, viewer [, learner, each actor]
    users.txt                       the router's `user:password` dictionary (usrpwd)
    <name>.json5                    each session's zenoh config, from templates/<name>.json5
                                    (the fleet's from templates/fleet_client_tls.json5)

Every private key, users.txt and the client configs (which hold their password) are mode 0600.
Keys are ECDSA P-256: zenoh's rustls (ring) accepts it and Ed25519 alike (both were tried
against a router), and P-256 is what the other TLS stacks a zenoh-pico device might carry
(mbedTLS) support too.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import re
import secrets
import string
import textwrap
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from navhd.fleet import keys as fleet_keys

ROUTER = "router"
CLIENTS = ("bridge", "operator", "viewer")
LEARNER = "learner"
FLEET_TEMPLATE = "fleet_client_tls"
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 7447
CA_NAME = "navhd zenoh CA"
CA_DAYS = 3650
LEAF_DAYS = 365
USERS_FILE = "users.txt"
# A zenoh key chunk (as navhd.bridge.keys requires of a robot name), or * for every robot.
_ROBOT = re.compile(r"^(\*|[A-Za-z0-9_\-.]+)$")
# Issued a few minutes in the past, so a peer whose clock is a little behind accepts it.
_CLOCK_SKEW = datetime.timedelta(minutes=5)
# Names an actor may not take: its CN would be another identity's (and get that identity's
# rights), or its files the CA's.
_RESERVED = frozenset((ROUTER, *CLIENTS, LEARNER, "ca"))


@dataclass(frozen=True)
class Credential:
    """One identity's certificate and private key files."""

    name: str
    cert: Path
    key: Path


@dataclass(frozen=True)
class ZenohLink:
    """What `make_zenoh_link` wrote; `passwords` and `configs` are keyed by identity."""

    folder: Path
    endpoint: str
    ca: Credential
    credentials: dict[str, Credential]
    users_file: Path
    passwords: dict[str, str]
    configs: dict[str, Path]
    fleet_actors: tuple[str, ...] = ()


def endpoint(host: str = DEFAULT_HOST, port: int = DEFAULT_PORT) -> str:
    """The router's zenoh endpoint: tls/127.0.0.1:7447, tls/[::1]:7447, tls/robot.lan:7447."""
    if not 0 < port < 65536:
        raise ValueError(f"port {port} is not in 1..65535")
    return f"tls/[{host}]:{port}" if ":" in host else f"tls/{host}:{port}"


def make_ca(common_name: str = CA_NAME, days: int = CA_DAYS
            ) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    """A self-signed CA that may sign leaf certificates only (path length 0)."""
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])
    now = datetime.datetime.now(datetime.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - _CLOCK_SKEW)
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_key_usage(cert_sign=True), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    return key, cert


def make_leaf(ca_key: ec.EllipticCurvePrivateKey, ca_cert: x509.Certificate, common_name: str,
              server_names: Iterable[str] = (), days: int = LEAF_DAYS
              ) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    """A certificate for `common_name` (the name zenoh's ACL matches), signed by the CA.

    With `server_names` (host names or IP addresses) it is also a server certificate: clients
    check the address they dial against these (verify_name_on_connect), not against the CN.
    """
    key = ec.generate_private_key(ec.SECP256R1())
    names = [_general_name(n) for n in dict.fromkeys(server_names)]
    usages = [ExtendedKeyUsageOID.CLIENT_AUTH]
    if names:  # a router also dials other routers, so it keeps client auth too
        usages.insert(0, ExtendedKeyUsageOID.SERVER_AUTH)
    now = datetime.datetime.now(datetime.UTC)
    builder = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)]))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - _CLOCK_SKEW)
        .not_valid_after(min(now + datetime.timedelta(days=days), ca_cert.not_valid_after_utc))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(_key_usage(cert_sign=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False
        )
    )
    if names:
        builder = builder.add_extension(x509.SubjectAlternativeName(names), critical=False)
    return key, builder.sign(ca_key, hashes.SHA256())


def write_private_key(path: str | Path, key: ec.EllipticCurvePrivateKey) -> Path:
    """PKCS#8 PEM, unencrypted (zenoh reads no passphrase), mode 0600 from its first byte."""
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                            serialization.NoEncryption())
    return write_secret(path, pem)


def write_certificate(path: str | Path, cert: x509.Certificate) -> Path:
    path = Path(path)
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return path


def write_secret(path: str | Path, data: bytes | str) -> Path:
    """Write a file only its owner may read: created 0600 under a temporary name, then renamed,
    so no reader ever sees it with wider permissions or half written."""
    path = Path(path)
    raw = data.encode() if isinstance(data, str) else data
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(raw)
    os.chmod(tmp, 0o600)  # O_CREAT honours the mode only for a new file
    os.replace(tmp, path)
    return path


def write_users_file(path: str | Path, users: Iterable[str]) -> dict[str, str]:
    """The router's usrpwd dictionary (one `user:password` a line), random passwords, 0600."""
    passwords = {user: secrets.token_urlsafe(24) for user in users}
    for user in passwords:
        if not user or ":" in user or user != user.strip():
            raise ValueError(f"user name {user!r} cannot go in a user:password line")
    write_secret(path, "".join(f"{u}:{p}\n" for u, p in passwords.items()))
    return passwords


def render_config(template: str, values: Mapping[str, str]) -> str:
    """A template with its ${name} placeholders filled; a placeholder without a value is an
    error (KeyError), so no config goes out with a hole in it."""
    return string.Template(template).substitute(values)


def make_zenoh_link(out: str | Path, templates: str | Path, host: str = DEFAULT_HOST,
                    port: int = DEFAULT_PORT, robot: str = "*",
                    deploy_dir: str | Path | None = None, days: int = LEAF_DAYS,
                    overwrite: bool = False, fleet_actors: Sequence[str] = ()) -> ZenohLink:
    """Make the CA, the router's and each client's certificate and password, and render
    `templates/{router,bridge,operator,viewer}.json5` into `out`.

    Args:
        out: folder to write into (made 0700 if new).
        templates: folder holding the JSON5 templates (bringup/zenoh in this repository).
        host: the router's address: it listens there, clients dial it, and its certificate
            names it (beside localhost and 127.0.0.1). 127.0.0.1 keeps the link on this host.
        port: the router's TCP port.
        robot: the robot name the ACL allows (one key chunk), or * for any robot.
        deploy_dir: the folder the configs name for the files, when they are copied elsewhere
            (e.g. /etc/navhd/zenoh); default `out`, made absolute.
        days: validity of the leaf certificates.
        overwrite: replace an earlier set in `out` (otherwise FileExistsError).
        fleet_actors: names of the fleet's actors (docs/FLEET.md): each gets an identity and
            `<actor>.json5`, the learner `learner.json5`, and the router the rules of
            `fleet_acl`. Empty: the robot link alone.
    """
    if not _ROBOT.match(robot):
        raise ValueError(f"robot {robot!r} is not one zenoh key chunk (letters, digits, _ - .) "
                         "nor *")
    actors = check_fleet_actors(fleet_actors, robot)
    out = Path(out)
    templates = Path(templates)
    link_names = (ROUTER, *CLIENTS)
    fleet_names = (LEARNER, *actors) if actors else ()
    names = (*link_names, *fleet_names)
    texts = {n: (templates / f"{n}.json5").read_text() for n in link_names}
    if fleet_names:
        if "${fleet_rules}" not in texts[ROUTER]:  # an older template would drop them silently
            raise ValueError(f"{templates / 'router.json5'} has no ${{fleet_rules}}: it cannot "
                             "carry the fleet's ACL")
        fleet_text = (templates / f"{FLEET_TEMPLATE}.json5").read_text()
        texts.update(dict.fromkeys(fleet_names, fleet_text))
    written = ["ca.pem", "ca.key", USERS_FILE,
               *(f"{n}{ext}" for n in names for ext in (".pem", ".key", ".json5"))]
    if not overwrite:
        present = [f for f in written if (out / f).exists()]
        if present:
            raise FileExistsError(f"{out} already holds {', '.join(present)} "
                                  "(overwrite=True replaces them)")
    if not out.exists():
        out.mkdir(parents=True, mode=0o700)
    refer = Path(deploy_dir) if deploy_dir is not None else out.resolve()

    ca_key, ca_cert = make_ca()
    write_certificate(out / "ca.pem", ca_cert)
    write_private_key(out / "ca.key", ca_key)
    ca = Credential("ca", out / "ca.pem", out / "ca.key")
    credentials: dict[str, Credential] = {}
    for name in names:
        server_names = ("localhost", "127.0.0.1", host) if name == ROUTER else ()
        key, cert = make_leaf(ca_key, ca_cert, name, server_names, days)
        credentials[name] = Credential(
            name, write_certificate(out / f"{name}.pem", cert),
            write_private_key(out / f"{name}.key", key))
    users_file = out / USERS_FILE
    passwords = write_users_file(users_file, names[1:])

    ep = endpoint(host, port)
    rules, subjects, policies = fleet_acl(actors) if actors else ([], [], [])
    common = {
        "endpoint": ep,
        "ca": _json_text(refer / "ca.pem"),
        "users_file": _json_text(refer / USERS_FILE),
        "robot": robot,
        # the tree a reader may subscribe to: a rule allows a declaration only when it
        # includes the declared key, so for every robot this is navhd/**, not navhd/*/**
        "robot_tree": "navhd/**" if robot == "*" else f"navhd/{robot}/**",
        "fleet_rules": _json5_items(rules),
        "fleet_subjects": _json5_items(subjects),
        "fleet_policies": _json5_items(policies),
    }
    configs: dict[str, Path] = {}
    for name in names:
        values = {**common, "cert": _json_text(refer / f"{name}.pem"),
                  "key": _json_text(refer / f"{name}.key"),
                  "user": name, "password": passwords.get(name, "")}
        text = render_config(texts[name], values)
        path = out / f"{name}.json5"
        if name == ROUTER:  # no secret in it: paths and rules
            path.write_text(text)
        else:
            write_secret(path, text)
        configs[name] = path
    return ZenohLink(out, ep, ca, credentials, users_file, passwords, configs, actors)


def check_fleet_actors(actors: Iterable[str], robot: str = "*") -> tuple[str, ...]:
    """`actors` as a tuple if each may be a fleet identity, else ValueError saying why."""
    actors = tuple(actors)
    for name in actors:
        fleet_keys.check_actor_name(name)
        if name in _RESERVED:
            raise ValueError(f"actor name {name!r} is taken by the link's own identities "
                             f"({', '.join(sorted(_RESERVED))})")
        if name == robot:  # the bridge could then put on the actor's keys as the robot's
            raise ValueError(f"actor name {name!r} is the robot's (--robot)")
    if len(set(actors)) != len(actors):
        raise ValueError(f"actor names repeat: {', '.join(actors)}")
    return actors


def fleet_acl(actors: Sequence[str]) -> tuple[list[dict], list[dict], list[dict]]:
    """The router's ACL rules, subjects and policies for a fleet of `actors` and its learner.

    A rule allows a message when one of its keys includes the message's key; for a declaration
    the declared key expression itself must be included (so the rule that tells an actor of the
    learner's `navhd/*/transition` subscription names `navhd/*/transition`, not the actor's own
    key). Declared publishers send only once they know of a matching subscriber, hence the
    egress declare_subscriber rules: without either, nothing its side puts left its host (tried
    on zenoh 1.10.2). A get needs no declare_queryable told to the actor (the router routes it;
    tried too), so none is.
    """
    model = [fleet_keys.MODEL_UPDATE]
    learner_reads = [fleet_keys.ALL_TRANSITIONS, fleet_keys.ALL_TELEMETRY]
    own = {a: [fleet_keys.transition_key(a), fleet_keys.telemetry_key(a)] for a in actors}

    def rule(id_: str, messages: list[str], flow: str, key_exprs: list[str],
             permission: str = "allow") -> dict:
        return {"id": id_, "messages": messages, "flows": [flow], "permission": permission,
                "key_exprs": key_exprs}

    rules = [
        *(rule(f"fleet_put_{a}", ["put"], "ingress", own[a]) for a in actors),
        rule("fleet_actor_models", ["declare_subscriber", "query"], "ingress", model),
        rule("fleet_actor_see_learner", ["declare_subscriber"], "egress", learner_reads),
        rule("fleet_actor_receive", ["put", "reply"], "egress", model),
        rule("fleet_learner_declare", ["declare_subscriber"], "ingress", learner_reads),
        rule("fleet_learner_publish", ["put", "declare_queryable", "reply"], "ingress", model),
        # each actor's own keys, not navhd/*/...: the robot's telemetry never reaches the
        # learner, and a key nobody may put is not one it may be sent either
        rule("fleet_learner_receive", ["put"], "egress", [k for a in actors for k in own[a]]),
        rule("fleet_learner_see_actors", ["declare_subscriber", "query"], "egress", model),
        # deny is weighed before allow (zenoh 1.10's policy_decision_point): with --robot * the
        # bridge's robot_data_put covers navhd/*/telemetry, an actor's key among them
        rule("fleet_keys_not_for_the_robot_link", ["put", "delete"], "ingress",
             [*(f"{fleet_keys.ROOT}/{a}/**" for a in actors),
              f"{fleet_keys.ROOT}/{fleet_keys.FLEET}/**"], permission="deny"),
    ]
    names = (LEARNER, *actors)
    subjects = [{"id": n, "cert_common_names": [n], "usernames": [n]} for n in names]
    shared = ["fleet_actor_models", "fleet_actor_see_learner", "fleet_actor_receive"]
    policies = [
        {"id": "fleet_learner", "subjects": [LEARNER],
         "rules": ["fleet_learner_declare", "fleet_learner_publish", "fleet_learner_receive",
                   "fleet_learner_see_actors"]},
        *({"id": f"fleet_{a}", "subjects": [a], "rules": [f"fleet_put_{a}", *shared]}
          for a in actors),
        {"id": "fleet_guard", "subjects": list(CLIENTS),
         "rules": ["fleet_keys_not_for_the_robot_link"]},
    ]
    return rules, subjects, policies


def fleet_configs(folder: str | Path, actors: Iterable[str]) -> dict[str, Path]:
    """The router's, the learner's and each actor's config in a set `make_zenoh_link` wrote;
    FileNotFoundError naming what is missing and how to make it."""
    folder = Path(folder)
    actors = tuple(actors)
    configs = {n: folder / f"{n}.json5" for n in (ROUTER, LEARNER, *actors)}
    missing = [p.name for p in configs.values() if not p.is_file()]
    if missing:
        raise FileNotFoundError(
            f"{folder} lacks {', '.join(missing)}: make the set with `navhd keys zenoh --out "
            f"{folder} --fleet-actors {','.join(actors)}`")
    return configs


def listen_endpoint(router_config: str | Path) -> str:
    """The one endpoint a rendered router config listens on (what its clients dial)."""
    import zenoh

    endpoints = json.loads(zenoh.Config.from_file(str(router_config)).get_json(
        "listen/endpoints"))
    if len(endpoints) != 1:
        raise ValueError(f"{router_config} listens on {endpoints}, not on one endpoint")
    return str(endpoints[0])


def _key_usage(cert_sign: bool) -> x509.KeyUsage:
    return x509.KeyUsage(
        digital_signature=not cert_sign, content_commitment=False, key_encipherment=False,
        data_encipherment=False, key_agreement=False, key_cert_sign=cert_sign,
        crl_sign=cert_sign, encipher_only=False, decipher_only=False)


def _general_name(name: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(name))
    except ValueError:
        return x509.DNSName(name)


def _json5_items(items: list[dict]) -> str:
    """Entries to follow a JSON5 list's fixed ones in a template: one field a line, each entry
    with its trailing comma, the lines after the first indented as the template's entries."""
    text = "".join("{\n" + "".join(f"  {k}: {json.dumps(v)},\n" for k, v in i.items()) + "},\n"
                   for i in items)
    return textwrap.indent(text, " " * 6).strip()


def _json_text(path: Path) -> str:
    """A path as the inside of a JSON string (the templates hold the quotes)."""
    return json.dumps(str(path))[1:-1]
