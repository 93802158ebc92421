"""The bridge's zenoh session: its configuration, put and subscribe.

Payloads are opaque bytes here (the node fills them with CDR); this module only knows zenoh.

Two ways to configure the session:

- `config_from_file(path)`: a JSON5 file given to zenoh as is (`zenoh.Config.from_file`), e.g.
  the `bridge.json5` that `navhd keys zenoh` renders (client of a TLS router, usrpwd, ACL);
- `zenoh_config(mode, connect, listen, multicast_scouting)`: a plain config built from the
  node's parameters, safe by default: no multicast scouting, and a peer or router with no
  `listen` endpoints listens on loopback only.

Why the loopback default: zenoh 1.10 left to itself listens on every interface
(`listen/endpoints` defaults to `tcp/[::]:0` for a peer, `tcp/[::]:7447` for a router: measured
with `ss -ltn`, `*:<port>`) and scouts by multicast, so an unconfigured bridge would take
commands from the whole LAN. An explicit empty list would listen nowhere, which leaves a peer
that nobody can reach.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

MODES = ("peer", "client", "router")
# What a peer or router listens on when no endpoint is given: this host only.
LOOPBACK_LISTEN = {"peer": ["tcp/127.0.0.1:0"], "router": ["tcp/127.0.0.1:7447"], "client": []}


def zenoh_config(
    mode: str = "peer",
    connect: list[str] | tuple[str, ...] = (),
    listen: list[str] | tuple[str, ...] = (),
    multicast_scouting: bool = False,
):
    """A zenoh.Config for the bridge.

    Args:
        mode: peer (default: talks to other peers directly), client (through a router), router.
        connect: endpoints to connect to, e.g. ["tcp/192.168.1.10:7447"].
        listen: endpoints to listen on, e.g. ["tcp/192.168.1.20:7447"]; none: loopback only
            (`LOOPBACK_LISTEN`), where zenoh's own default is every interface.
        multicast_scouting: find peers on the LAN by multicast (and be found); off by default.
    """
    import zenoh

    if mode not in MODES:
        raise ValueError(f"zenoh mode must be one of {MODES}, got {mode!r}")
    for ep in (*connect, *listen):
        if "/" not in ep:
            raise ValueError(f"zenoh endpoint {ep!r} lacks a protocol (e.g. tcp/HOST:PORT)")
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen) or LOOPBACK_LISTEN[mode]))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast_scouting)))
    return conf


def config_from_file(path: str | Path):
    """The zenoh.Config in a JSON5 file, as zenoh reads it (it refuses unknown keys).

    Raises:
        ValueError: the file is missing, unreadable, or not a config zenoh accepts.
    """
    import zenoh

    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise ValueError(f"{path}: zenoh cannot load it as a config: {exc}") from None


def describe(config) -> str:
    """mode and endpoints of a config, for a log line."""
    def get(key: str):
        try:
            return json.loads(config.get_json(key))
        except Exception:  # noqa: BLE001 (a key this zenoh lacks)
            return None

    return (f"mode {get('mode') or 'peer'}, connect {get('connect/endpoints') or []}, "
            f"listen {get('listen/endpoints')}, multicast scouting "
            f"{'on' if get('scouting/multicast/enabled') is not False else 'off'}")


class ZenohMirror:
    """One zenoh session: declared publishers per key, subscribers with byte callbacks."""

    def __init__(self, config) -> None:
        import zenoh

        self._zenoh = zenoh
        try:
            self.session = zenoh.open(config)
        except zenoh.ZError as exc:  # a router that refuses us or is down, a port in use
            raise ConnectionError(f"zenoh could not open a session: {exc}") from None
        self._publishers: dict[str, Any] = {}  # zenoh.Publisher (zenoh is imported lazily)
        self._subscribers: list[Any] = []
        self._lock = threading.Lock()
        self.put_errors = 0

    def put(self, key: str, payload: bytes) -> None:
        with self._lock:
            pub = self._publishers.get(key)
            if pub is None:
                pub = self._publishers[key] = self.session.declare_publisher(key)
        try:
            pub.put(payload)
        except self._zenoh.ZError:  # a closing session; the frame is still on ROS
            self.put_errors += 1

    def subscribe(self, key: str, callback: Callable[[str, bytes], None]) -> None:
        def on_sample(sample) -> None:
            callback(str(sample.key_expr), sample.payload.to_bytes())

        self._subscribers.append(self.session.declare_subscriber(key, on_sample))

    def close(self) -> None:
        for sub in self._subscribers:
            sub.undeclare()
        with self._lock:
            for pub in self._publishers.values():
                pub.undeclare()
            self._publishers.clear()
        self.session.close()
