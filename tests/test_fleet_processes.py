"""Three actor processes and a learner through a router (issue 12 part 4's "done when").

Real processes, a real zenoh router (router-mode session; zenohd when NAVHD_ZENOHD names one),
real signatures. Waits on the counters each process writes, never on fixed sleeps.
"""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest
import waiting
from navhd_bringup.fleet.launch import LEARNER, Fleet, FleetPlan, free_port

from navhd.fleet import keys
from navhd.fleet.codec import decode_model_update, encode_model_update
from navhd.fleet.session import make_config, open_session
from navhd.fleet.stats import read_json
from navhd.security.signing import generate_keypair

pytestmark = pytest.mark.slow
START_S = 240.0  # cold starts import torch: a minute each on a busy 2-core machine


class Watched:
    """The fleet as tests/helpers/waiting sees a process: alive while none of its processes
    has failed, its output the failures."""

    name = "fleet"

    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet

    def alive(self) -> bool:
        return not self.fleet.failed()

    @property
    def output(self) -> str:
        return f"exited: {self.fleet.failed()}"


def wait_for(cond, timeout: float, what: str, fleet: Fleet):
    return waiting.wait_for(cond, timeout, what, [Watched(fleet)], poll=0.2)


def put_until(session, payload: bytes, cond, timeout: float, what: str, fleet: Fleet):
    """Put a model update every second until `cond` holds. A put is best effort: while the
    learner is stopped the actors' transitions fill the router's queues, and a put that meets a
    full queue is dropped (the overflow test counts those), so one put may never arrive."""
    return waiting.resend_until(lambda: session.put(keys.MODEL_UPDATE, payload), cond, timeout,
                                what, [Watched(fleet)], period=1.0, poll=0.2)


@pytest.fixture
def fleet(tmp_path):
    key, pub = generate_keypair(tmp_path / "keys")
    plan = FleetPlan(
        out=tmp_path / "run", actors=3, num_envs=4, port=free_port(),
        zenohd=os.environ.get("NAVHD_ZENOHD", ""), signing_key=str(key),
        trusted_keys=(str(pub),),
        learner_args=["--learning-starts", "200", "--publish-every", "20",
                      "--inbox", "2000", "--stats-period", "0.2"])
    with Fleet(plan) as f:
        f.start()
        yield f


def _stats(fleet: Fleet, name: str) -> dict:
    return read_json(fleet.stats_path(name)) or {}


def test_three_actors_feed_one_learner_and_all_take_its_signed_models(fleet):
    names = fleet.actor_names()

    def every_actor_heard():
        actors = _stats(fleet, LEARNER).get("inbox", {}).get("actors", {})
        return all(actors.get(n, {}).get("received", 0) > 0 for n in names)

    wait_for(every_actor_heard, START_S, "every actor's Transitions at the learner", fleet)

    def every_actor_updated():
        return all(_stats(fleet, n).get("model_version", 0) >= 1 for n in names)

    wait_for(every_actor_updated, START_S, "a ModelUpdate at every actor", fleet)
    # stats are periodic snapshots: an actor's may show the model before the learner's shows
    # the publish, so that count is waited on, not read once
    wait_for(lambda: _stats(fleet, LEARNER).get("published", 0) >= 1, 30,
             "the learner's stats counting its publish", fleet)
    learner = _stats(fleet, LEARNER)
    assert learner["published"] >= 1 and learner["inbox"]["undecodable"] == 0
    for n in names:
        a = _stats(fleet, n)
        assert a["refused"] == {} and a["models_accepted"] >= 1, a

    # An operator on the router puts an unsigned model and replays a genuine, older one, while
    # the learner is paused (a newer genuine update would otherwise supersede them unjudged).
    session = open_session(make_config(connect=[fleet.plan.endpoint]))
    try:
        replies = list(session.get(keys.MODEL_UPDATE, timeout=10.0))
        latest = next(r.ok.payload.to_bytes() for r in replies if r.ok is not None)
        rogue = encode_model_update(4_000_000_000, b"x" * 64, time.time_ns())
        # Every actor strictly past the replayed version first: an actor still at it or below
        # (a lagging one on a loaded machine) would rightly take the replay as newer.
        replayed = decode_model_update(latest, "test").version
        wait_for(lambda: all(_stats(fleet, n).get("model_version", 0) > replayed
                             for n in names),
                 START_S, f"every actor past the replayed v{replayed}", fleet)
        fleet.procs[LEARNER].send_signal(signal.SIGSTOP)
        put_until(session, rogue, lambda: all(_stats(fleet, n)["refused"].get("unsigned", 0)
                                              >= 1 for n in names),
                  60, "the unsigned update refused", fleet)
        # what was latest once is stale by now
        put_until(session, latest, lambda: all(_stats(fleet, n)["refused"].get("not newer", 0)
                                               >= 1 for n in names),
                  60, "the replay refused", fleet)
    finally:
        fleet.procs[LEARNER].send_signal(signal.SIGCONT)
        session.close()
    for n in names:
        assert _stats(fleet, n)["model_version"] < 4_000_000_000


STOPPED_PUTS = 15_000  # per actor while the learner is stopped


def test_a_stopped_learner_never_stops_the_actors_and_an_actor_rejoins(fleet):
    names = fleet.actor_names()
    wait_for(lambda: all(_stats(fleet, n).get("model_version", 0) >= 1 for n in names),
             START_S, "a model at every actor", fleet)
    learner = fleet.procs[LEARNER]
    learner.send_signal(signal.SIGSTOP)  # the slowest learner there is
    try:
        before = {n: _stats(fleet, n)["transitions"] for n in names}
        # each actor keeps stepping: tens of thousands of transitions put while nobody reads
        # them, more than the router's and the sockets' buffers hold (2,000 each did not
        # overflow them in one run: nothing was lost, so nothing was counted)
        wait_for(lambda: all(_stats(fleet, n)["transitions"] > before[n] + STOPPED_PUTS
                             for n in names), 120, "actors stepping past a stopped learner",
                 fleet)
    finally:
        learner.send_signal(signal.SIGCONT)
    received = _stats(fleet, LEARNER)["inbox"]["received"]
    wait_for(lambda: _stats(fleet, LEARNER)["inbox"]["received"] > received + 1000, 120,
             "the learner receiving again", fleet)

    # What it missed is counted, not hidden. A gap is seen only when the first transition after
    # it arrives, behind whatever the router and the sockets still held from before the stop
    # (more than 1,000 on a loaded machine): wait for the count, not for a number received.
    def missed() -> dict | None:
        inbox = _stats(fleet, LEARNER)["inbox"]
        return inbox if inbox["lost"] + inbox["overflow"] > 0 else None

    try:
        wait_for(missed, 120, "the learner counting what it missed (lost + overflow > 0)", fleet)
    except AssertionError as exc:
        raise AssertionError(f"{exc}: {_stats(fleet, LEARNER)['inbox']}") from None

    # actor1 crashes and comes back: a new incarnation, with the current model from the get.
    old = _stats(fleet, "actor1")
    fleet.kill("actor1")
    assert fleet.restart_dead_actors() == ["actor1"]
    wait_for(lambda: _stats(fleet, "actor1").get("incarnation") not in (None,
                                                                         old["incarnation"]),
             START_S, "actor1 restarted", fleet)
    wait_for(lambda: _stats(fleet, LEARNER)["inbox"]["actors"]["actor1"]["rejoins"] >= 1,
             START_S, "the learner seeing actor1 rejoin", fleet)
    wait_for(lambda: _stats(fleet, "actor1").get("model_version", 0) >= 1, 60,
             "actor1's model after rejoining", fleet)
    versions = np.array([_stats(fleet, n)["model_version"] for n in names])
    assert (versions >= 1).all()
