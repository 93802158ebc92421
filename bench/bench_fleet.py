"""Many actors, one learner over a zenoh router: throughput, and a learning curve.

1. Transitions per second into the learner (its inbox) with 1, 2 and 3 actor processes through a
   router (router-mode zenoh session; `--zenohd PATH` for the real one), each actor 16 worlds,
   the learner training as it would; against one in-process actor: the same Actor and
   FleetLearner in one loop, transitions handed over with no transport at all.
2. Reward against wall time of 3 actors against 1, the learner stopping after the same number of
   updates in both: every ModelUpdate is captured on the way (a zenoh subscriber of this
   process) with its arrival time, and afterwards a sample of them is evaluated greedily on the
   same seeded episodes.

Writes bench/results/fleet.json, with the load average at start and end: on a shared 2-core
machine every process here competes with the others (and with whoever else is running), so the
figures say what this host did then; re-measure on an idle machine.

    .venv/bin/python bench/bench_fleet.py [--window 20] [--updates 60000] [--skip-curve]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from navhd_bringup.cli.envs import make_vector_env
from navhd_bringup.fleet.actor import Actor, ActorSettings
from navhd_bringup.fleet.launch import LEARNER, Fleet, FleetPlan, free_port

from navhd.checkpoint import load_checkpoint
from navhd.fleet import keys
from navhd.fleet.codec import decode_model_update
from navhd.fleet.learner import FleetLearner, LearnerSettings
from navhd.fleet.session import make_config, open_session
from navhd.fleet.stats import read_json
from navhd.learn.evaluate import evaluate
from navhd.policy import Policy
from navhd.security.signing import generate_keypair

RESULTS = Path(__file__).resolve().parent / "results" / "fleet.json"
ENVS = 16
START_TIMEOUT = 300.0


def wait_until(cond, timeout: float, what: str, fleet: Fleet | None = None):
    deadline = time.monotonic() + timeout
    while not (value := cond()):
        if fleet is not None and fleet.failed():
            raise RuntimeError(f"{fleet.failed()} exited while waiting for {what}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out waiting for {what}")
        time.sleep(0.2)
    return value


def fleet_rate(n_actors: int, window: float, work: Path, keyfiles, zenohd: str) -> dict:
    """Steady-state transitions/s into the learner with `n_actors` actor processes."""
    key, pub = keyfiles
    plan = FleetPlan(out=work / f"rate{n_actors}", actors=n_actors, num_envs=ENVS,
                     port=free_port(), zenohd=zenohd, signing_key=str(key),
                     trusted_keys=(str(pub),), learner_args=["--stats-period", "0.5"])
    with Fleet(plan) as fleet:
        fleet.start()
        names = fleet.actor_names()

        def learner() -> dict:
            return read_json(fleet.stats_path(LEARNER)) or {}

        def warm():  # every actor heard and the learner updating
            s = learner()
            heard = s.get("inbox", {}).get("actors", {})
            return s.get("updates", 0) > 0 and all(heard.get(n, {}).get("received", 0) > 0
                                                   for n in names)

        wait_until(warm, START_TIMEOUT, f"{n_actors} actors warm", fleet)
        a = learner()
        time.sleep(window)  # the measurement window itself
        b = learner()
    dt = b["uptime_s"] - a["uptime_s"]
    per_actor = {n: (b["inbox"]["actors"][n]["received"] - a["inbox"]["actors"][n]["received"])
                 / dt for n in names}
    return {
        "actors": n_actors, "window_s": dt,
        "transitions_per_s": (b["inbox"]["received"] - a["inbox"]["received"]) / dt,
        "per_actor_per_s": per_actor,
        "updates_per_s": (b["updates"] - a["updates"]) / dt,
        "lost": b["inbox"]["lost"] - a["inbox"]["lost"],
        "overflow": b["inbox"]["overflow"] - a["inbox"]["overflow"],
    }


def in_process_rate(window: float, work: Path) -> dict:
    """One Actor and the FleetLearner in one loop: no zenoh between them, no CDR."""
    session = open_session(make_config("peer", connect=()))
    try:
        learner = FleetLearner(LearnerSettings(out=str(work / "inproc")), session)

        def emit(batch, envs, episodes, steps):
            from navhd.fleet.codec import Received

            for i in range(len(envs)):
                learner.inbox.put("inproc", Received(
                    "0", int(envs[i]), int(episodes[i]), int(steps[i]), batch.obs[i],
                    int(batch.actions[i]), float(batch.rewards[i]), batch.next_obs[i],
                    bool(batch.terminated[i]), bool(batch.truncated[i])))

        actor = Actor(ActorSettings("inproc", num_envs=ENVS, seed=1000), emit)
        try:
            while learner.updates == 0:  # warm: replay filled, learning
                actor.step()
                learner.step()
            r0, u0, t0 = learner.inbox.received, learner.updates, time.perf_counter()
            while time.perf_counter() - t0 < window:
                actor.step()
                learner.step()
            dt = time.perf_counter() - t0
        finally:
            actor.stop()
        out = {"actors": "1 in-process", "window_s": dt,
               "transitions_per_s": (learner.inbox.received - r0) / dt,
               "updates_per_s": (learner.updates - u0) / dt}
        learner.close()
        return out
    finally:
        session.close()


def curve(n_actors: int, updates: int, work: Path, keyfiles, zenohd: str, points: int,
          episodes: int) -> dict:
    """(wall s, version, greedy reward) of a run that stops after `updates` updates."""
    key, pub = keyfiles
    port = free_port()
    plan = FleetPlan(out=work / f"curve{n_actors}", actors=n_actors, num_envs=ENVS, port=port,
                     zenohd=zenohd, signing_key=str(key), trusted_keys=(str(pub),),
                     learner_args=["--max-updates", str(updates), "--publish-every", "250"])
    captured: list[tuple[float, int, bytes]] = []
    lock = threading.Lock()
    with Fleet(plan) as fleet:
        fleet.start_router()
        session = open_session(make_config(connect=[plan.endpoint]))
        try:
            def on_update(sample) -> None:
                u = decode_model_update(sample.payload.to_bytes(), keys.MODEL_UPDATE)
                with lock:
                    captured.append((time.monotonic(), u.version, u.data))

            sub = session.declare_subscriber(keys.MODEL_UPDATE, on_update)
            for i in range(n_actors):  # actors first: the clock starts when all step
                fleet.start_actor(i)
            wait_until(lambda: all((read_json(fleet.stats_path(n)) or {}).get("steps", 0) > 0
                                   for n in fleet.actor_names()), START_TIMEOUT,
                       "actors stepping", fleet)
            fleet.start_learner()
            wait_until(lambda: (read_json(fleet.stats_path(LEARNER)) or {}).get("updates", 0)
                       > 0, START_TIMEOUT, "the learner updating", fleet)
            start = time.monotonic() - (read_json(fleet.stats_path(LEARNER)) or {})["uptime_s"]
            wait_until(lambda: fleet.procs[LEARNER].poll() is not None, 1800,
                       f"{updates} updates")
            final = read_json(fleet.stats_path(LEARNER)) or {}
            sub.undeclare()
        finally:
            session.close()
    picks = np.unique(np.linspace(0, len(captured) - 1, points).round().astype(int))
    rows = []
    env = make_vector_env(episodes, seed=123)
    for i in picks:
        t, version, data = captured[i]
        policy = Policy.from_checkpoint(load_checkpoint(data), version=version)
        stats = evaluate(lambda obs, p=policy: np.asarray(p.act(obs)[0]), env, episodes, 123)
        rows.append({"wall_s": round(t - start, 2), "version": version,
                     "reward_mean": stats["reward_mean"],
                     "distance_mean": stats["distance_mean"]})
    return {"actors": n_actors, "updates": final.get("updates"),
            "learner_wall_s": final.get("uptime_s"),
            "transitions_received": final.get("inbox", {}).get("received"),
            "points": rows}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--window", type=float, default=20.0, help="s measured per throughput run")
    p.add_argument("--updates", type=int, default=60_000, help="learner updates per curve run")
    p.add_argument("--points", type=int, default=10, help="models evaluated per curve")
    p.add_argument("--episodes", type=int, default=30, help="greedy episodes per model")
    p.add_argument("--zenohd", default=os.environ.get("NAVHD_ZENOHD", ""))
    p.add_argument("--skip-curve", action="store_true")
    args = p.parse_args()
    result: dict = {"machine": platform.platform(), "cpus": os.cpu_count(),
                    "loadavg_start": os.getloadavg(),
                    "router": args.zenohd or "router-mode Python zenoh session",
                    "envs_per_actor": ENVS}
    with tempfile.TemporaryDirectory(prefix="bench_fleet_") as tmp:
        work = Path(tmp)
        keyfiles = generate_keypair(work / "keys")
        rates = [in_process_rate(args.window, work)]
        print(json.dumps(rates[-1]), flush=True)
        for n in (1, 2, 3):
            rates.append(fleet_rate(n, args.window, work, keyfiles, args.zenohd))
            print(json.dumps(rates[-1]), flush=True)
        result["throughput"] = rates
        if not args.skip_curve:
            result["curve_updates"] = args.updates
            result["curves"] = [curve(n, args.updates, work, keyfiles, args.zenohd,
                                      args.points, args.episodes) for n in (1, 3)]
            for c in result["curves"]:
                print(json.dumps(c), flush=True)
    result["loadavg_end"] = os.getloadavg()
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2))
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
