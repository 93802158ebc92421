"""A fleet actor: a batched simulator stepped under the learner's latest model, over zenoh.

    python -m navhd_bringup.fleet.actor --name a0 --connect tcp/ROUTER:7447 \
        --trusted-keys .navhd/keys/navhd_signing.pub

Every valid step of its `num_envs` worlds goes out as one Transition on
`navhd/<name>/transition` (CDR). Actions are epsilon-greedy under the newest ModelUpdate from
`navhd/fleet/model_update` (random until the first one); epsilon decays with the episodes this
actor finished. Updates pass `navhd.model_gate` as they do in policy_node: a signature by one of
`trusted_keys`, a version newer than the running model; anything else is refused and counted by
cause. They are loaded in their own thread, newest first, so a model load never stalls stepping.
On start the actor asks the learner (a zenoh get) for its latest model, so a restarted actor
rejoins with the current one. Puts never wait: a slow learner costs samples, not steps.
"""

from __future__ import annotations

import argparse
import logging
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from navhd.checkpoint import CheckpointError, load_checkpoint
from navhd.fleet import keys
from navhd.fleet.codec import (
    FORMAT_CHECKPOINT,
    ActorTelemetry,
    CodecError,
    decode_model_update,
    encode_telemetry,
    encode_transitions,
)
from navhd.fleet.learner import add_zenoh_arguments, zenoh_config_from_args
from navhd.fleet.session import DroppingPublisher, open_session, stop_on_signals
from navhd.fleet.stats import write_json_atomic
from navhd.learn.data import TransitionArrays
from navhd.learn.dqn import DQNConfig, epsilon_at
from navhd.learn.envs import VectorStepper
from navhd.model_gate import INVALID_MODEL, ModelGate, Update, UpdateRefused
from navhd.policy import Policy
from navhd.security.signing import TrustStore
from navhd_bringup.cli.envs import make_vector_env, sim_layout

log = logging.getLogger("navhd.fleet.actor")

# (batch, envs, episodes, steps) -> None: where an actor's transitions go.
Emit = Callable[[TransitionArrays, np.ndarray, np.ndarray, np.ndarray], None]


@dataclass
class ActorSettings:
    name: str
    """This actor's key chunk: navhd/<name>/transition."""
    num_envs: int = 16
    """Worlds stepped together (one VectorMicrobotEnv)."""
    seed: int = 0
    """Seeds the worlds and the exploration; give each actor its own."""
    profile: str = "nominal"
    """Simulator profile (navhd_sim.profiles)."""
    sensors: int = 8
    """Sensors of the simulated robot (8 = the default layout)."""
    eps_start: float = 1.0
    eps_decay: float = 0.995
    """Epsilon is multiplied by this after every episode this actor finishes."""
    eps_min: float = 0.05
    trusted_keys: tuple[str, ...] = ()
    """Public keys (.pub files or folders) whose signed ModelUpdates are taken."""
    allow_unsigned: bool = False
    """Development switch: take unsigned updates too (anyone on the zenoh network can then
    choose what the actors do)."""
    max_steps: int = 0
    """Vector steps before stopping (0: run until stopped)."""
    stats: str = ""
    """JSON file rewritten with the counters every 0.5 s; '' = none."""
    telemetry_period: float = 1.0
    """s between Telemetry puts on navhd/<name>/telemetry."""


class Actor:
    """Steps the worlds; `emit` takes each step's transitions (zenoh, or in-process)."""

    def __init__(self, s: ActorSettings, emit: Emit) -> None:
        import torch

        torch.set_num_threads(1)  # one small forward pass per step
        keys.check_actor_name(s.name)
        self.s = s
        self.emit = emit
        self.incarnation = f"{os.getpid():x}.{time.time_ns() & 0xFFFFFFFF:x}"  # unique, not random
        layout = sim_layout(None if s.sensors == 8 else s.sensors)
        self.stepper = VectorStepper(make_vector_env(s.num_envs, s.seed, profile=s.profile,
                                                     layout=layout), seed=s.seed)
        self.width = int(self.stepper.obs.shape[1])
        self.rng = np.random.default_rng([s.seed, 1])  # exploration, apart from the worlds
        self.eps = DQNConfig(eps_start=s.eps_start, eps_decay=s.eps_decay, eps_min=s.eps_min)
        trust = TrustStore.from_files(s.trusted_keys) if s.trusted_keys else None
        self.gate = ModelGate(FORMAT_CHECKPOINT, trust, s.allow_unsigned, running_version=0)
        self.policy: Policy | None = None
        self.episode = np.zeros(s.num_envs, np.int64)
        self.step_in_episode = np.zeros(s.num_envs, np.int64)
        self.steps = 0
        self.transitions = 0
        self.episodes = 0
        self.undecodable_updates = 0
        self.superseded = 0  # updates replaced by a later arrival before the loader took them
        self.returns: deque[float] = deque(maxlen=100)
        self.started = time.monotonic()
        self._mail: list[Update] = []
        self._mail_cv = threading.Condition()
        self._stop = threading.Event()
        self._loader = threading.Thread(target=self._load_loop, name="model-loader", daemon=True)
        self._loader.start()
        if trust is None and not s.allow_unsigned:
            log.warning("%s: no trusted keys: every model update is refused (hot swap "
                        "disabled); the actor explores at random", s.name)
        elif trust is None:
            log.warning("%s: allow_unsigned: ANY model update on %s is taken", s.name,
                        keys.MODEL_UPDATE)

    # --- model updates (zenoh threads hand in, one loader thread decides) ------------------
    def offer_update(self, payload: bytes, origin: str) -> None:
        """A ModelUpdate's CDR bytes from zenoh; the latest waits for the loader thread."""
        try:
            update = decode_model_update(payload, origin)
        except CodecError:
            self.undecodable_updates += 1
            return
        with self._mail_cv:
            # The latest arrival replaces one still waiting, as in policy_node: judging by the
            # waiting one's version would let an unsigned v4e9 shadow every genuine update.
            if self._mail:
                self.superseded += 1
            self._mail[:] = [update]
            self._mail_cv.notify()

    def _load_loop(self) -> None:
        while True:
            with self._mail_cv:
                while not self._mail and not self._stop.is_set():
                    self._mail_cv.wait()
                if self._stop.is_set():
                    return
                update = self._mail.pop()
            self._load(update)

    def _load(self, update: Update) -> None:
        try:
            self.gate.admit(update)  # format, CRC, signature, version: nothing parsed yet
            try:
                ckpt = load_checkpoint(update.data, expect_d=self.width)
                candidate = Policy.from_checkpoint(ckpt, version=update.version)
            except (CheckpointError, ValueError, KeyError, RuntimeError, TypeError) as exc:
                self.gate.refuse(INVALID_MODEL)
                raise UpdateRefused(INVALID_MODEL, f"checkpoint refused: {exc}") from None
        except UpdateRefused as exc:
            if self.gate.first_of_cause(exc.cause):
                log.error("%s: refusing model update v%d from %s (%s): %s; further refusals "
                          "for this cause are counted, not logged", self.s.name, update.version,
                          update.origin, exc.cause, exc)
            return
        self.policy = candidate  # one reference swap: a step sees the old model or the new
        self.gate.accept(update.version)

    # --- stepping --------------------------------------------------------------------------
    @property
    def model_version(self) -> int:
        return self.policy.version if self.policy is not None else 0

    def epsilon(self) -> float:
        return 1.0 if self.policy is None else epsilon_at(self.eps, self.episodes)

    def actions(self, obs: np.ndarray) -> np.ndarray:
        n = len(obs)
        random_actions = self.rng.integers(0, 4, n)
        policy = self.policy
        if policy is None:
            return random_actions
        greedy, _ = policy.act(obs)
        explore = self.rng.random(n) < self.epsilon()
        return np.where(explore, random_actions, np.asarray(greedy, np.int64))

    def step(self) -> None:
        result = self.stepper.step(self.actions(self.stepper.obs))
        valid = result.valid
        envs = np.flatnonzero(valid)
        self.emit(result.transitions, envs, self.episode[valid], self.step_in_episode[valid])
        self.step_in_episode[valid] += 1
        for i, stats in zip(result.finished_envs, result.finished, strict=True):
            self.episode[i] += 1
            self.step_in_episode[i] = 0
            self.returns.append(stats.reward)
        self.episodes += len(result.finished)
        self.steps += 1
        self.transitions += len(envs)

    def stop(self) -> None:
        self._stop.set()
        with self._mail_cv:
            self._mail_cv.notify_all()
        self._loader.join(5.0)

    def snapshot(self) -> dict[str, Any]:
        return {
            "name": self.s.name, "incarnation": self.incarnation,
            "uptime_s": time.monotonic() - self.started, "steps": self.steps,
            "transitions": self.transitions, "episodes": self.episodes,
            "epsilon": self.epsilon(), "model_version": self.model_version,
            "models_accepted": self.gate.accepted, "refused": dict(self.gate.refused),
            "undecodable_updates": self.undecodable_updates, "superseded": self.superseded,
            "gate": self.gate.mode,
            "recent_return_mean": float(np.mean(self.returns)) if self.returns else None,
        }


class ZenohActor:
    """An Actor on a zenoh session: transitions and telemetry out, model updates in."""

    def __init__(self, s: ActorSettings, session: Any) -> None:
        self.session = session
        self.transition_pub = DroppingPublisher(session, keys.transition_key(s.name))
        self.telemetry_pub = DroppingPublisher(session, keys.telemetry_key(s.name))
        self.actor = Actor(s, self._emit)
        self._sub = session.declare_subscriber(
            keys.MODEL_UPDATE,
            lambda sample: self.actor.offer_update(sample.payload.to_bytes(), keys.MODEL_UPDATE))
        self._last_report = (time.monotonic(), 0)

    def _emit(self, batch: TransitionArrays, envs: np.ndarray, episodes: np.ndarray,
              steps: np.ndarray) -> None:
        for payload in encode_transitions(batch, envs, episodes, steps,
                                          self.actor.incarnation, time.time_ns()):
            self.transition_pub.put(payload)

    def ask_for_model(self, timeout: float = 2.0) -> None:
        """The learner's latest model, if a learner answers (a rejoining actor's catch-up)."""
        for reply in self.session.get(keys.MODEL_UPDATE, timeout=timeout):
            if reply.ok is not None:
                self.actor.offer_update(reply.ok.payload.to_bytes(), "get " + keys.MODEL_UPDATE)

    def report(self) -> None:
        now, steps = time.monotonic(), self.actor.steps
        t0, steps0 = self._last_report
        period = (now - t0) / (steps - steps0) if steps > steps0 else 0.0
        self._last_report = (now, steps)
        a = self.actor
        self.telemetry_pub.put(encode_telemetry(ActorTelemetry(
            int((now - a.started) * 1000), period, self.transition_pub.put_ok,
            self.transition_pub.put_failed, a.model_version), time.time_ns()))
        if a.s.stats:
            doc = a.snapshot()
            doc["transitions_not_put"] = self.transition_pub.put_failed
            write_json_atomic(a.s.stats, doc)

    def run(self, stop: threading.Event) -> None:
        next_stats = next_telemetry = 0.0
        s = self.actor.s
        while not stop.is_set() and not (s.max_steps and self.actor.steps >= s.max_steps):
            self.actor.step()
            now = time.monotonic()
            if now >= next_telemetry:
                self.report()
                next_telemetry = now + s.telemetry_period
                next_stats = now + 0.5
            elif s.stats and now >= next_stats:
                write_json_atomic(s.stats, self.actor.snapshot())
                next_stats = now + 0.5
        self.report()

    def close(self) -> None:
        self.actor.stop()
        self._sub.undeclare()
        self.transition_pub.undeclare()
        self.telemetry_pub.undeclare()


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m navhd_bringup.fleet.actor",
                                description=__doc__.splitlines()[0])
    p.add_argument("--name", required=True)
    defaults = ActorSettings(name="")
    for name in ("num_envs", "seed", "profile", "sensors", "eps_start", "eps_decay", "eps_min",
                 "max_steps", "stats", "telemetry_period"):
        value = getattr(defaults, name)
        p.add_argument("--" + name.replace("_", "-"), type=type(value), default=value)
    p.add_argument("--trusted-keys", action="append", default=[])
    p.add_argument("--allow-unsigned", action="store_true")
    p.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: never)")
    add_zenoh_arguments(p)
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    args = parse_args(argv)
    fields = {k: v for k, v in vars(args).items() if k in ActorSettings.__dataclass_fields__}
    fields["trusted_keys"] = tuple(fields["trusted_keys"])
    try:
        settings = ActorSettings(**fields)
        keys.check_actor_name(settings.name)
        config = zenoh_config_from_args(args)
    except ValueError as exc:
        print(f"error: actor: {exc}")
        return 2
    stop = stop_on_signals(args.seconds)
    try:
        session = open_session(config)
    except ConnectionError as exc:
        print(f"error: actor {settings.name}: {exc}")
        return 2
    try:
        actor = ZenohActor(settings, session)
        actor.ask_for_model()
        log.info("%s: %d worlds, transitions on %s, models from %s (%s)", settings.name,
                 settings.num_envs, keys.transition_key(settings.name), keys.MODEL_UPDATE,
                 actor.actor.gate.mode)
        actor.run(stop)
        actor.close()
    finally:
        session.close()
    stop.set()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
