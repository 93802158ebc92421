"""On-board learning measured with the simulator in the loop (issue 16 part 2).

For each seed: the shipped policy's blob runs on a board; it learns for `minutes` of robot time
(5 Hz frames) in the `field` profile, one robot, episodes back to back (a collision ends one and
the robot is placed again), from its own reward (reinforcement) and/or a host teacher's labels
(imitation: a teacher's action, sent only where it disagrees: the scripted demonstrator, which
sees the sonars as the robot does, or the full-state search oracle, navhd_sim.oracle, the
ceiling of issue 15, which the host can run because it runs the simulator; on a real robot a
person's teleop labels stand where these do); then learning is
switched off and `trials` test episodes are played with the adapted C, beside the same episodes
played zero-shot (the flashed C). The test episodes are `navhd eval`'s (one env each, the eval
seed), so adapted and zero-shot pair up episode by episode; the learning episodes use other
seeds (1000 + seed).

Two boards run the same integers: `ReferenceBoard` (navhd.export.adapt, in-process) and
`FirmwareBoard` (the app image under QEMU, over its UART; see FirmwareBoard). The headline is
the firmware's; the reference is for trying settings quickly.

    python -m navhd_bringup.experiments.adapt_hil --board firmware --minutes 20 --seeds 0 1 2
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from navhd.export import adapt
from navhd.export.fixed_point import (
    MAX_UNKNOWN,
    FixedPointNavHD,
    from_blob,
    observe_q15,
    ranges_to_mm,
)
from navhd_bringup.experiments.adapt_settings import Settings

FRAME_HZ = 5.0
PROFILE = "field"
LEARN_SEED_OFFSET = 1000


class Board(Protocol):
    def start(self, s: Settings) -> None: ...
    def stop(self) -> None: ...
    def rollback(self) -> None: ...
    def decide(self, stamp: int, ranges: np.ndarray) -> int: ...
    def label(self, stamp: int, action: int) -> None: ...
    def status(self) -> dict[str, int]: ...


class ReferenceBoard:
    """The firmware's learner rules in Python (navhd.export.adapt), bit for bit."""

    def __init__(self, blob: bytes) -> None:
        self.model: FixedPointNavHD = from_blob(blob)
        self.learner: adapt.Learner | None = None
        self.c_q, self.k_q = self.model.c_q.copy(), self.model.k_q.copy()
        self.rollbacks = 0

    def start(self, s: Settings) -> None:
        self.learner = adapt.Learner(self.model, s.mode, s.rate, s.max_step, s.close_mm,
                                     s.rollback_below_q8)
        self.learner.c_q, self.learner.k_q = self.c_q, self.k_q  # goes on from the C it has

    def stop(self) -> None:
        if self.learner is not None:
            self.learner.mode = adapt.OFF

    def rollback(self) -> None:
        self.c_q, self.k_q = self.model.c_q.copy(), self.model.k_q.copy()
        self.learner = None

    def decide(self, stamp: int, ranges: np.ndarray) -> int:
        if int(np.isnan(ranges).sum()) > MAX_UNKNOWN:
            return 0  # the fail-safe STOP: no decision, nothing learnt
        s = observe_q15(ranges, self.model)
        ln = self.learner
        if ln is None:
            from navhd.export.fixed_point import infer

            return int(infer(self._current(), s)[1][0])
        action, _ = ln.decide((stamp, 0), s)
        if ln.observe(adapt.nearest_mm(ranges_to_mm(ranges))):
            # the learner restored the flashed C and switched itself off, keeping its counters
            # (frames, updates, reward average) for the status, as the firmware does
            self.rollbacks += 1
        self.c_q, self.k_q = ln.c_q, ln.k_q
        return action

    def _current(self) -> FixedPointNavHD:
        m = self.model
        return FixedPointNavHD(m.version, m.shift, m.score_scale, m.max_range_mm, m.b_q,
                               m.b_phase, self.c_q, self.k_q, m.fine_start, m.fine_shift)

    def label(self, stamp: int, action: int) -> None:
        if self.learner is not None:
            self.learner.label((stamp, 0), action)
            self.c_q, self.k_q = self.learner.c_q, self.learner.k_q

    def status(self) -> dict[str, int]:
        ln = self.learner
        return {"updates": ln.updates if ln else 0, "refused": ln.refused if ln else 0,
                "frames": ln.frames if ln else 0, "rollbacks": self.rollbacks,
                "reward_avg_q8": ln.reward_avg_q8 if ln else 0,
                "c_changed": int(np.sum(self.c_q != self.model.c_q))}

    def blob(self) -> bytes:
        from navhd.export.fixed_point import to_blob

        return adapt.adapted_blob(to_blob(self.model), self.c_q, self.k_q)


@dataclass
class _Stamper:
    n: int = 0

    def next(self) -> int:
        self.n += 1
        return self.n


def _env(num_envs: int, seed: int) -> Any:
    from navhd_sim.vector_env import VectorMicrobotEnv

    return VectorMicrobotEnv(num_envs, profile=PROFILE, seed=seed)


def learn(board: Board, settings: Settings, minutes: float, seed: int,
          teacher: str | None = None) -> dict[str, Any]:
    """`minutes` of robot time learning in the field: one robot, episodes back to back;
    `teacher` (TEACHERS) labels the frames where it would act otherwise."""
    from navhd.learn.envs import VectorStepper
    from navhd_bringup.experiments.hil import _FrameTap

    frames = int(round(minutes * 60 * FRAME_HZ))
    tap = _FrameTap(_env(1, LEARN_SEED_OFFSET + seed))
    stepper = VectorStepper(tap, seed=LEARN_SEED_OFFSET + seed)
    stamps = _Stamper()
    want_for = None if teacher is None else teacher_for(teacher, tap.env, LEARN_SEED_OFFSET + seed)
    board.start(settings)
    distances: list[float] = []
    labels = 0
    t0 = time.perf_counter()
    try:
        for _ in range(frames):
            assert tap.ranges is not None
            ranges = tap.ranges[0]
            stamp = stamps.next()
            action = board.decide(stamp, ranges)
            if want_for is not None:
                want = want_for(ranges)
                if want != action:
                    board.label(stamp, want)
                    labels += 1
            result = stepper.step(np.array([action]))
            distances += [s.distance for s in result.finished]
    finally:
        tap.env.close()
    board.stop()
    return {"frames": frames, "episodes": len(distances), "labels": labels,
            "learn_distance_mean": float(np.mean(distances)) if distances else float("nan"),
            "learn_s": time.perf_counter() - t0, **board.status()}


def evaluate(board: Board, trials: int, seed: int) -> list[float]:
    """`navhd eval`'s test episodes (one env each, `seed`) acted by the board, learning off."""
    from navhd.learn.evaluate import run_episodes
    from navhd_bringup.experiments.hil import _FrameTap

    tap = _FrameTap(_env(trials, seed))
    stamps = _Stamper()

    def act(obs: np.ndarray) -> np.ndarray:
        assert tap.ranges is not None
        out = np.zeros(len(obs), dtype=np.int64)
        for i in np.flatnonzero(~tap.over):
            out[i] = board.decide(stamps.next(), tap.ranges[i])
        return out

    try:
        return [s.distance for s in run_episodes(act, tap, trials, seed)]
    finally:
        tap.env.close()


TEACHERS = ("demonstrator", "oracle")


def teacher_for(name: str, env: Any, seed: int) -> Callable[[np.ndarray], int]:
    """The action a teacher wants for the robot's current frame: the demonstrator from its
    ranges (metres), the oracle from the env's full state (it ignores the ranges; it reads the
    state before the step, as the robot's decision is about to be applied)."""
    if name == "demonstrator":
        from navhd.demonstrator import ScriptedDemonstrator
        from navhd.layout import default_layout

        demo = ScriptedDemonstrator(default_layout())
        return lambda ranges: int(demo.act(ranges))
    if name == "oracle":
        from navhd_sim.oracle import Oracle

        oracle = Oracle(env, seed=seed)
        one = np.zeros((env.num_envs, 1))
        return lambda ranges: int(oracle.act_batch(one)[0])
    raise ValueError(f"teacher must be one of {TEACHERS}, got {name!r}")


def run(board: Board, settings: Settings, minutes: float, seeds: list[int], trials: int,
        eval_seed: int, teacher: str | None) -> dict[str, Any]:
    from navhd_bringup.experiments.stats import bootstrap_ci

    rows = []
    zero, adapted = [], []
    for seed in seeds:
        board.rollback()
        z = evaluate(board, trials, eval_seed + seed)
        info = learn(board, settings, minutes, seed, teacher)
        a = evaluate(board, trials, eval_seed + seed)
        zero += z
        adapted += a
        rows.append({"seed": seed, "zero_shot": z, "adapted": a, **info})
        print(json.dumps(rows[-1]), flush=True)
    diff = np.asarray(adapted) - np.asarray(zero)
    return {
        "minutes": minutes, "trials": trials, "seeds": seeds, "settings": settings.__dict__,
        "imitation": teacher is not None, "teacher": teacher, "rows": rows,
        "zero_shot_mean": float(np.mean(zero)), "zero_shot_ci": bootstrap_ci(zero),
        "adapted_mean": float(np.mean(adapted)), "adapted_ci": bootstrap_ci(adapted),
        "paired_gain_mean": float(diff.mean()), "paired_gain_ci": bootstrap_ci(diff),
    }


def main(argv: list[str] | None = None) -> int:
    from navhd_bringup.qemu import shipped_blob

    p = argparse.ArgumentParser(prog="python -m navhd_bringup.experiments.adapt_hil")
    p.add_argument("--board", choices=("reference", "firmware"), default="reference")
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--eval-seed", type=int, default=123)
    p.add_argument("--imitation", action="store_true", help="a teacher's labels too")
    p.add_argument("--teacher", choices=TEACHERS, default="demonstrator",
                   help="who labels with --imitation (default: the scripted demonstrator)")
    p.add_argument("--no-reinforce", action="store_true")
    p.add_argument("--rate", type=int, default=adapt.DEFAULT_RATE)
    p.add_argument("--max-step", type=int, default=adapt.DEFAULT_MAX_STEP)
    p.add_argument("--close-mm", type=int, default=adapt.DEFAULT_CLOSE_MM)
    p.add_argument("--rollback-below-q8", type=int, default=adapt.DEFAULT_ROLLBACK_BELOW_Q8)
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args(argv)
    mode = (0 if a.no_reinforce else adapt.REINFORCE) | (adapt.IMITATION if a.imitation else 0)
    settings = Settings(mode=mode, rate=a.rate, max_step=a.max_step, close_mm=a.close_mm,
                        rollback_below_q8=a.rollback_below_q8)
    teacher = a.teacher if a.imitation else None
    blob = shipped_blob()
    if a.board == "reference":
        result = run(ReferenceBoard(blob), settings, a.minutes, a.seeds, a.trials, a.eval_seed,
                     teacher)
    else:
        from navhd_bringup.experiments.adapt_board import FirmwareBoard  # QEMU only here

        with FirmwareBoard() as fw:
            result = run(fw, settings, a.minutes, a.seeds, a.trials, a.eval_seed, teacher)
    result["board"] = a.board
    line = json.dumps({k: v for k, v in result.items() if k != "rows"})
    print(line, flush=True)
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
