"""Opening a fleet process's zenoh session, and putting without ever blocking.

By default every fleet process is a zenoh *client* of one router (`zenohd`, or the router-mode
session `navhd fleet` starts): actors and the learner then need only the router's endpoint, and
the router is where TLS, passwords and the ACL are enforced (docs/FLEET.md). The safe defaults of
the bridge's session apply (`navhd.bridge.zenoh_mirror.zenoh_config`): no multicast scouting, and
a peer or router listens on loopback unless told otherwise.
"""

from __future__ import annotations

import signal
import threading
import time
from typing import Any

from navhd.bridge.zenoh_mirror import config_from_file, zenoh_config

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


def make_config(mode: str = "client", connect: list[str] | tuple[str, ...] = (DEFAULT_ROUTER,),
                listen: list[str] | tuple[str, ...] = (), config_file: str = "") -> Any:
    """A zenoh.Config: the JSON5 file as is when given (e.g. one `navhd keys zenoh` rendered),
    else one built from mode and endpoints. ValueError for a bad mode, endpoint or file."""
    if config_file:
        return config_from_file(config_file)
    return zenoh_config(mode, list(connect), list(listen), multicast_scouting=False)


def open_session(config: Any, wait_s: float = 10.0) -> Any:
    """zenoh.open(config), retried for `wait_s` while the router is not up yet.

    A zenoh client fails at once when no router answers; a fleet is often started all at once,
    so its processes wait for the router a while instead. ConnectionError after `wait_s`.
    """
    import zenoh

    deadline = time.monotonic() + wait_s
    delay = 0.05
    while True:
        try:
            return zenoh.open(config)
        except zenoh.ZError as exc:
            if time.monotonic() + delay > deadline:
                raise ConnectionError(f"zenoh could not open a session in {wait_s:g} s: "
                                      f"{exc}") from None
        time.sleep(delay)  # a retry back-off, not a wait for a condition we could observe
        delay = min(delay * 2, 1.0)


class DroppingPublisher:
    """A publisher whose put never waits: when zenoh's queue toward a slow reader is full the
    sample is dropped (CongestionControl.DROP), and a put zenoh refuses is counted."""

    def __init__(self, session: Any, key: str) -> None:
        import zenoh

        self._zerror = zenoh.ZError
        self.key = key
        self._pub = session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.DROP)
        self.put_ok = 0
        self.put_failed = 0

    def put(self, payload: bytes) -> None:
        try:
            self._pub.put(payload)
            self.put_ok += 1
        except self._zerror:  # the session is closing
            self.put_failed += 1

    def undeclare(self) -> None:
        self._pub.undeclare()


def stop_on_signals(seconds: float = 0.0) -> threading.Event:
    """An Event set by SIGINT or SIGTERM, or after `seconds` when > 0: the loops end between
    steps and write their stats."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if seconds > 0:
        timer = threading.Timer(seconds, stop.set)
        timer.daemon = True  # a process that ends first must not wait for it
        timer.start()
    return stop
