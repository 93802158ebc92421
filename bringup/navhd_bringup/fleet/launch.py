"""Start a fleet on this host: a zenoh router, one learner and N actors, each its own process.

The router is `zenohd` when a path to it is given (what a real deployment runs), else the
router-mode Python session `navhd.fleet.router`; the learner and the actors are zenoh clients of
it, so the same processes run unchanged across machines when they are given the router's
endpoint instead (docs/FLEET.md). With `tls` every process runs on its own config from a set
`navhd keys zenoh --fleet-actors` rendered: mutual TLS, a password each, the router's ACL.
Each process logs to `<out>/logs/<name>.log` and keeps its counters in `<out>/<name>.json`.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from navhd.security.zenoh_tls import fleet_configs, listen_endpoint

ROUTER, LEARNER = "router", "learner"


def actor_name(i: int) -> str:
    return f"actor{i}"


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port nobody listens on now (another process may take it before we do)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def host_port(endpoint: str) -> tuple[str, int]:
    """("127.0.0.1", 7447) of tcp/127.0.0.1:7447 or tls/127.0.0.1:7447, ("::1", 7447) of
    tls/[::1]:7447."""
    address = endpoint.split("/", 1)[1]
    host, port = address.rsplit(":", 1)
    return host.strip("[]"), int(port)


def wait_for_port(host: str, port: int, timeout: float, proc: subprocess.Popen) -> None:
    """Return once `host:port` accepts a connection; RuntimeError if `proc` dies or time's up."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the router exited with status {proc.returncode} before "
                               f"listening on {host}:{port}")
        try:
            with socket.create_connection((host, port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.1)  # polling the port: there is no event to wait on
    raise RuntimeError(f"no router listening on {host}:{port} after {timeout:g} s")


@dataclass
class FleetPlan:
    out: Path
    """Folder of the run: the learner's checkpoint, logs, every process's counters."""
    actors: int = 3
    num_envs: int = 16
    """Worlds per actor process."""
    seed: int = 0
    """Actor i runs seed + 1000 (i + 1); the learner runs seed."""
    host: str = "127.0.0.1"
    port: int = 7447
    zenohd: str = ""
    """Path of a zenohd binary to route with; '' = the Python router-mode session."""
    signing_key: str = ""
    """The learner signs with it; '' = unsigned (then actors need allow_unsigned)."""
    trusted_keys: tuple[str, ...] = ()
    allow_unsigned: bool = False
    learner_args: list[str] = field(default_factory=list)
    """Extra `python -m navhd.fleet.learner` flags, e.g. ['--publish-every', '100']."""
    actor_args: list[str] = field(default_factory=list)
    python: str = sys.executable
    tls: str = ""
    """Folder of a set from `navhd keys zenoh --fleet-actors actor0,actor1,...`: each process
    runs on its config there, the router on its router.json5 (whose endpoint replaces host and
    port); '' = plain tcp."""

    @property
    def endpoint(self) -> str:
        if self.tls:
            return listen_endpoint(Path(self.tls) / f"{ROUTER}.json5")
        return f"tcp/{self.host}:{self.port}"


class Fleet:
    """The processes of one plan; a context manager that stops them all on exit."""

    def __init__(self, plan: FleetPlan) -> None:
        if plan.actors < 0:
            raise ValueError(f"actors must be >= 0, got {plan.actors}")
        self.plan = plan
        # checked before anything is made: FileNotFoundError says how to make a missing set
        self.tls_configs = fleet_configs(plan.tls, self.actor_names()) if plan.tls else {}
        self.endpoint = plan.endpoint
        self.out = Path(plan.out)
        (self.out / "logs").mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen] = {}
        self.restarts: dict[str, int] = {}

    def zenoh_args(self, name: str) -> list[str]:
        """How process `name` reaches the router: its TLS config, or the plain endpoint."""
        if self.tls_configs:
            return ["--zenoh-config", str(self.tls_configs[name])]
        return ["--connect", self.endpoint]

    def stats_path(self, name: str) -> Path:
        return self.out / f"{name}.json"

    def _spawn(self, name: str, argv: list[str]) -> subprocess.Popen:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        log = open(self.out / "logs" / f"{name}.log", "ab")  # noqa: SIM115 (the child owns it)
        try:
            proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=env,
                                    start_new_session=True)  # Ctrl-C goes to us, we stop them
        finally:
            log.close()
        self.procs[name] = proc
        return proc

    def start_router(self, timeout: float = 60.0) -> None:
        p = self.plan
        config = self.tls_configs.get(ROUTER)
        if p.zenohd:
            argv = ([p.zenohd, "-c", str(config)] if config else
                    [p.zenohd, "--listen", self.endpoint, "--no-multicast-scouting"])
        else:
            argv = [p.python, "-m", "navhd.fleet.router",
                    *(["--zenoh-config", str(config)] if config else ["--listen", self.endpoint])]
        wait_for_port(*host_port(self.endpoint), timeout, self._spawn(ROUTER, argv))

    def start_learner(self) -> None:
        p = self.plan
        argv = [p.python, "-m", "navhd.fleet.learner", "--out", str(self.out / "learner"),
                *self.zenoh_args(LEARNER), "--seed", str(p.seed),
                "--stats", str(self.stats_path(LEARNER)), *p.learner_args]
        if p.signing_key:
            argv += ["--signing-key", p.signing_key]
        self._spawn(LEARNER, argv)

    def start_actor(self, i: int) -> None:
        p = self.plan
        name = actor_name(i)
        argv = [p.python, "-m", "navhd_bringup.fleet.actor", "--name", name,
                *self.zenoh_args(name), "--num-envs", str(p.num_envs),
                "--seed", str(p.seed + 1000 * (i + 1)), "--stats", str(self.stats_path(name)),
                *p.actor_args]
        for k in p.trusted_keys:
            argv += ["--trusted-keys", k]
        if p.allow_unsigned:
            argv.append("--allow-unsigned")
        self._spawn(name, argv)

    def start(self) -> Fleet:
        self.start_router()
        self.start_learner()
        for i in range(self.plan.actors):
            self.start_actor(i)
        return self

    def actor_names(self) -> list[str]:
        return [actor_name(i) for i in range(self.plan.actors)]

    def kill(self, name: str) -> None:
        """SIGKILL one process (a crash, for the tests) and reap it."""
        proc = self.procs[name]
        proc.kill()
        proc.wait(10)

    def restart_dead_actors(self) -> list[str]:
        """Start again every actor whose process has ended; their names."""
        again = []
        for i, name in enumerate(self.actor_names()):
            proc = self.procs.get(name)
            if proc is not None and proc.poll() is not None:
                self.start_actor(i)
                self.restarts[name] = self.restarts.get(name, 0) + 1
                again.append(name)
        return again

    def failed(self) -> dict[str, int]:
        """Processes that ended with a non-zero status: name -> status."""
        return {n: p.returncode for n, p in self.procs.items()
                if p.poll() is not None and p.returncode != 0}

    def stop(self, timeout: float = 30.0) -> dict[str, int]:
        """SIGTERM the actors, then the learner, then the router; SIGKILL what outlives
        `timeout`. Returns each process's exit status."""
        order = [n for n in self.procs if n not in (LEARNER, ROUTER)] + [LEARNER, ROUTER]
        for group in (order[:-2], [LEARNER], [ROUTER]):
            live = [self.procs[n] for n in group if n in self.procs]
            for proc in live:
                if proc.poll() is None:
                    proc.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + timeout
            for proc in live:
                try:
                    proc.wait(max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(10)
        return {n: p.returncode for n, p in self.procs.items()}

    def __enter__(self) -> Fleet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
