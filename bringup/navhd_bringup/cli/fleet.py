"""`navhd fleet`: a zenoh router, one learner and N actor processes on this host (docs/FLEET.md).

Secure by default like `navhd bringup`: the learner signs with the workspace key and the actors
trust only its public key; `--insecure` is the development switch. `--tls [DIR]` runs every
process over mutual TLS with its own password and the router's ACL, on the configs
`navhd keys zenoh --fleet-actors actor0,...` rendered into DIR. Prints a status line every
few seconds, restarts an actor that dies (`--restart`), and stops everything after `--seconds`
(0: at Ctrl-C). Across machines, run the three roles by hand (docs/FLEET.md).
"""

from __future__ import annotations

import argparse
import json
import signal
import threading
import time
from pathlib import Path

from navhd.fleet.stats import read_json
from navhd_bringup.cli.keys import DEFAULT_ZENOH_DIR
from navhd_bringup.fleet.launch import LEARNER, ROUTER, Fleet, FleetPlan
from navhd_bringup.security import workspace_keys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--actors", type=int, default=3, help="actor processes")
    p.add_argument("--envs", type=int, default=16, help="simulated worlds per actor")
    p.add_argument("--seconds", type=float, default=60.0, help="run time; 0 = until Ctrl-C")
    p.add_argument("--out", default="runs/fleet", help="checkpoint, logs and counters")
    p.add_argument("--host", default="127.0.0.1", help="address the router listens on")
    p.add_argument("--port", type=int, default=7447)
    p.add_argument("--zenohd", default="", help="route with this zenohd binary instead of a "
                                                "router-mode Python session")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--restart", action="store_true", help="start again an actor that dies")
    p.add_argument("--insecure", action="store_true",
                   help="unsigned ModelUpdates, taken by every actor (development only)")
    p.add_argument("--tls", nargs="?", const=str(DEFAULT_ZENOH_DIR), default="", metavar="DIR",
                   help="run over the mutual-TLS configs and ACL that `navhd keys zenoh "
                        "--fleet-actors actor0,...` rendered into DIR (default "
                        f"{DEFAULT_ZENOH_DIR}); the router listens where they say, not on "
                        "--host/--port")
    p.add_argument("--learner-arg", action="append", default=[],
                   help="passed to the learner, e.g. --learner-arg=--publish-every=100")
    p.add_argument("--actor-arg", action="append", default=[], help="passed to every actor")
    p.add_argument("--status-every", type=float, default=5.0, help="s between status lines")


def status_line(fleet: Fleet) -> str:
    learner = read_json(fleet.stats_path(LEARNER)) or {}
    inbox = learner.get("inbox", {})
    actors = []
    for name in fleet.actor_names():
        a = read_json(fleet.stats_path(name)) or {}
        actors.append(f"{name} v{a.get('model_version', '-')} "
                      f"ret {a.get('recent_return_mean') or float('nan'):.0f}")
    return (f"learner: {inbox.get('received', 0)} transitions in (lost {inbox.get('lost', 0)}, "
            f"overflow {inbox.get('overflow', 0)}), {learner.get('updates', 0)} updates, "
            f"v{learner.get('version', 0)} | " + ", ".join(actors))


def run(args: argparse.Namespace) -> int:
    signing_key, trusted = "", ()
    if args.insecure:
        print("WARNING: --insecure: ModelUpdates go out unsigned and every actor takes any "
              "update anyone puts on the zenoh network")
    else:
        key, pub = workspace_keys(print)
        signing_key, trusted = str(key), (str(pub),)
    plan = FleetPlan(out=Path(args.out), actors=args.actors, num_envs=args.envs,
                     seed=args.seed, host=args.host, port=args.port, zenohd=args.zenohd,
                     signing_key=signing_key, trusted_keys=trusted,
                     allow_unsigned=args.insecure, learner_args=list(args.learner_arg),
                     actor_args=list(args.actor_arg), tls=args.tls)
    try:
        fleet = Fleet(plan)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: --tls: {exc}")
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    end = time.monotonic() + args.seconds if args.seconds > 0 else float("inf")
    with fleet:
        try:
            fleet.start()
        except RuntimeError as exc:
            print(f"error: {exc} (see {plan.out}/logs/)")
            return 1
        link = f"mutual TLS and the ACL of {plan.tls}" if plan.tls else "plain tcp"
        print(f"fleet: router on {fleet.endpoint} ({link}), a learner, {plan.actors} actors; "
              f"logs and counters in {plan.out}")
        while not stop.wait(min(args.status_every, max(0.0, end - time.monotonic()))):
            if time.monotonic() >= end:
                break
            if args.restart:
                for name in fleet.restart_dead_actors():
                    print(f"{name} had stopped: started again")
            failed = fleet.failed()
            if LEARNER in failed or ROUTER in failed or (failed and not args.restart):
                print(f"error: processes exited: {failed} (see {plan.out}/logs/)")
                return 1
            print(status_line(fleet), flush=True)
    print(status_line(fleet))
    print(json.dumps(read_json(fleet.stats_path(LEARNER)) or {}, indent=1))
    return 0
