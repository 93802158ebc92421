"""The fleet's learner: Transitions from every actor over zenoh in, signed ModelUpdates out.

    python -m navhd.fleet.learner --out runs/fleet --connect tcp/ROUTER:7447 \
        --signing-key .navhd/keys/navhd_signing.key --stats runs/fleet/learner.json

zenoh's threads decode `navhd/*/transition` samples into the bounded `TransitionInbox`; one loop
drains it into an `OnlineLearner` (Double DQN, the learner_node's), runs the updates the new
transitions pay for, and every `publish_every` updates signs the new checkpoint and puts it on
`navhd/fleet/model_update`, where a queryable also answers the latest one to an actor that
(re)joins. Nothing here waits on an actor.

What limits it: the learner makes `updates_per_transition` updates per transition only while it
keeps up; the credit of updates owed is capped at `max_credit`, and transitions beyond what the
learner can pay for still enter the replay but buy no update (counted as `credit_dropped`).
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

from navhd.fleet import keys
from navhd.fleet.codec import CodecError, decode_telemetry, encode_model_update, to_arrays
from navhd.fleet.inbox import TransitionInbox
from navhd.fleet.session import DEFAULT_ROUTER, make_config, open_session, stop_on_signals
from navhd.fleet.stats import write_json_atomic
from navhd.layout import default_layout, ring_layout
from navhd.learn.dqn import DQNConfig
from navhd.learn.online import OnlineConfig, OnlineLearner
from navhd.security.signing import Signer

log = logging.getLogger("navhd.fleet.learner")


@dataclass
class LearnerSettings:
    out: str
    """Folder of the checkpoint (model.pt); a learner restarted on it resumes."""
    model_name: str = "navhd"
    """Registry model of a fresh start."""
    sensors: int = 8
    """Sensors of a fresh model (8 = the default layout)."""
    publish_every: int = 200
    """Gradient updates between ModelUpdates."""
    learning_starts: int = 1000
    """Transitions in the replay before the first update."""
    updates_per_transition: float = 0.25
    """Replay ratio: updates paid for by each transition received."""
    max_updates_per_tick: int = 50
    """Updates between two looks at the inbox."""
    max_credit: float = 1000.0
    """Updates owed at most; what transitions would pay beyond it is dropped and counted."""
    max_updates: int = 0
    """Stop after this many updates (0: run until stopped)."""
    tick: float = 0.02
    """s to wait when there was nothing to do."""
    inbox: int = 50_000
    """Transitions the inbox holds before it drops the oldest."""
    seed: int = 0
    """Seeds replay sampling and a fresh model."""
    signing_key: str = ""
    """Ed25519 private key that signs every ModelUpdate; '' = unsigned (actors refuse them)."""
    stats: str = ""
    """JSON file rewritten with the counters every `stats_period` s; '' = none."""
    stats_period: float = 0.5


class FleetLearner:
    """One learner on an open zenoh session (the caller owns and closes the session)."""

    def __init__(self, settings: LearnerSettings, session: Any) -> None:
        import torch
        import zenoh

        torch.set_num_threads(1)  # small models: threads cost more than they give
        self.s = settings
        layout = default_layout() if settings.sensors == 8 else ring_layout(settings.sensors)
        self.learner = OnlineLearner(
            settings.out, model_name=settings.model_name, hyper={"d": len(layout)},
            layout=layout, dqn=DQNConfig(learning_starts=settings.learning_starts),
            online=OnlineConfig(settings.publish_every, settings.learning_starts,
                                settings.updates_per_transition),
            seed=settings.seed)
        self.signer = Signer.from_file(settings.signing_key) if settings.signing_key else None
        if self.signer is None:
            log.warning("no signing key: ModelUpdates go out unsigned, and actors with "
                        "trusted keys refuse them")
        self.inbox = TransitionInbox(settings.inbox)
        self.session = session
        self._latest: bytes | None = None
        self._latest_lock = threading.Lock()
        self.telemetry: dict[str, dict[str, Any]] = {}
        self.bad_telemetry = 0
        self.published = 0
        self.queries = 0  # gets on navhd/fleet/model_update, answered or not (no model yet)
        self.credit_dropped = 0.0
        self.wrong_width = 0
        self.started = time.monotonic()
        self._model_pub = session.declare_publisher(
            keys.MODEL_UPDATE, congestion_control=zenoh.CongestionControl.BLOCK)
        self._subs = [
            session.declare_subscriber(keys.ALL_TRANSITIONS, self._on_transition),
            session.declare_subscriber(keys.ALL_TELEMETRY, self._on_telemetry),
        ]
        self._queryable = session.declare_queryable(keys.MODEL_UPDATE, self._on_query)

    # --- zenoh threads: short, never raise -------------------------------------------------
    def _on_transition(self, sample: Any) -> None:
        self.inbox.on_sample(str(sample.key_expr), sample.payload.to_bytes())

    def _on_telemetry(self, sample: Any) -> None:
        try:
            t = decode_telemetry(sample.payload.to_bytes())
            actor = keys.actor_of(str(sample.key_expr))
        except (CodecError, ValueError):
            self.bad_telemetry += 1
            return
        self.telemetry[actor] = {"model_version": t.model_version, "uptime_ms": t.uptime_ms,
                                 "transitions_put": t.transitions_put,
                                 "step_period": t.step_period}

    def _on_query(self, query: Any) -> None:
        self.queries += 1
        with self._latest_lock:
            latest = self._latest
        if latest is not None:
            query.reply(keys.MODEL_UPDATE, latest)

    # --- the loop --------------------------------------------------------------------------
    @property
    def updates(self) -> int:
        return int(self.learner.trainer.updates)

    def step(self) -> bool:
        """Drain the inbox, learn, publish when a version is due. True if anything was done."""
        rows = self.inbox.drain()
        if rows:
            batch, wrong = to_arrays(rows, self.learner.num_sensors)
            self.wrong_width += wrong
            self.learner.add(batch)
            excess = self.learner.credit - self.s.max_credit
            if excess > 0:
                self.credit_dropped += excess
                self.learner.credit = self.s.max_credit
        before = self.updates
        if self.learner.step(self.s.max_updates_per_tick):
            self.publish(*self.learner.new_version())
        return bool(rows) or self.updates > before

    def publish(self, version: int, data: bytes) -> None:
        fmt = 1  # ModelUpdate.FORMAT_CHECKPOINT
        kid, sig = "", b""
        if self.signer is not None:
            signature = self.signer.sign(version, fmt, data)
            kid, sig = signature.key_id, signature.signature
        payload = encode_model_update(version, data, time.time_ns(), kid, sig, fmt)
        with self._latest_lock:
            self._latest = payload
        self._model_pub.put(payload)
        self.published += 1
        log.info("published model v%d (%d bytes, %s)", version, len(data),
                 f"signed by {kid}" if kid else "UNSIGNED")

    def run(self, stop: threading.Event) -> None:
        next_stats = 0.0
        while not stop.is_set():
            if not self.step():
                stop.wait(self.s.tick)
            if self.s.max_updates and self.updates >= self.s.max_updates:
                break
            if self.s.stats and time.monotonic() >= next_stats:
                write_json_atomic(self.s.stats, self.snapshot())
                next_stats = time.monotonic() + self.s.stats_period
        if self.s.stats:
            write_json_atomic(self.s.stats, self.snapshot())

    def snapshot(self) -> dict[str, Any]:
        return {
            "uptime_s": time.monotonic() - self.started,
            "updates": self.updates, "version": self.learner.version,
            "published": self.published, "queries": self.queries,
            "replay": len(self.learner.trainer.replay),
            "transitions_added": self.learner.transitions, "rejected": self.learner.rejected,
            "wrong_width": self.wrong_width, "credit_dropped": self.credit_dropped,
            "inbox": self.inbox.snapshot(), "telemetry": dict(self.telemetry),
            "bad_telemetry": self.bad_telemetry,
        }

    def close(self) -> None:
        self._queryable.undeclare()
        for sub in self._subs:
            sub.undeclare()
        self._model_pub.undeclare()


def add_zenoh_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", default="client", choices=("client", "peer", "router"))
    p.add_argument("--connect", action="append", default=None,
                   help=f"zenoh endpoint to connect to (repeatable; default {DEFAULT_ROUTER})")
    p.add_argument("--listen", action="append", default=[], help="zenoh endpoint to listen on")
    p.add_argument("--zenoh-config", default="",
                   help="a zenoh JSON5 file used as is (e.g. from navhd keys zenoh); replaces "
                        "--mode/--connect/--listen")


def zenoh_config_from_args(args: argparse.Namespace) -> Any:
    connect = args.connect if args.connect is not None else [DEFAULT_ROUTER]
    return make_config(args.mode, connect, args.listen, args.zenoh_config)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m navhd.fleet.learner",
                                description=__doc__.splitlines()[0])
    defaults = LearnerSettings(out="")
    p.add_argument("--out", required=True)
    for name in ("model_name", "sensors", "publish_every", "learning_starts",
                 "updates_per_transition", "max_updates_per_tick", "max_credit", "max_updates",
                 "tick", "inbox", "seed", "signing_key", "stats", "stats_period"):
        value = getattr(defaults, name)
        p.add_argument("--" + name.replace("_", "-"), type=type(value), default=value)
    p.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: never)")
    add_zenoh_arguments(p)
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    args = parse_args(argv)
    try:
        config = zenoh_config_from_args(args)
    except ValueError as exc:
        print(f"error: {exc}")
        return 2
    fields = {k: v for k, v in vars(args).items()
              if k in LearnerSettings.__dataclass_fields__}
    settings = LearnerSettings(**fields)
    stop = stop_on_signals(args.seconds)
    try:
        session = open_session(config)
    except ConnectionError as exc:
        print(f"error: learner: {exc}")
        return 2
    try:
        learner = FleetLearner(settings, session)
        log.info("learning from %s, publishing on %s", keys.ALL_TRANSITIONS, keys.MODEL_UPDATE)
        learner.run(stop)
        learner.close()
    finally:
        session.close()
    stop.set()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
