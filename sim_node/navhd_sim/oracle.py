"""An oracle policy: the ceiling the learned policies are measured against (issue 15).

It sees the full state of each world (robot pose, pillars, every chaser's position, heading,
phase, timers and pause, the latency queue) and searches the four primitives ahead with the
simulator's own rules (`world.Worlds`: wheel_command, update_chasers, move_kinematic, outcome),
run on copies of the state. It does not see the sonars, so their noise does not touch it.

Search: 48 open-loop plans, "action a0 for j steps (j = 1, 4 or 8), then a1 held for the rest
of the horizon" (a0, a1 in the four primitives: turn away, then go straight or circle). Each is
rolled out `samples` times with the chasers drawing their own randomness (walk noise, pauses,
phase lengths) from the oracle's generator, never from the env's: the oracle does not know the
world's future draws, it plans against sampled continuations. A plan's value aggregates its
samples (`aggregate="worst"`, the default: the worst case; or "mean", the expectation), a first
action's value is its best plan's, and the oracle takes the best first action, replanning every
step (receding horizon).

Score of a rollout: the reward the env pays (alpha - 100 beta, summed up to the first collision)
plus `distance_weight` per metre travelled before it, less `collision_cost` more for a collision
early in the horizon than late; optionally (`terminal_weight`) a value for the rollouts alive at
the horizon's end. Ties go to FORWARD, then the turns, then STOP.

It is a search, not a proven optimum: its distance is a lower bound on what these worlds allow
this robot (open-loop plans cannot express every escape; corners with a chaser closing in are
where it loses).

Cost: one batched step of (worlds x 48 x samples) rows per horizon step, no sensing.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .world import Worlds

STATE_FIELDS = (
    "pose", "body_vel", "circles", "chaser_vel", "chaser_heading", "chaser_mode", "chaser_timer",
    "chaser_pause", "pending", "distance", "steps", "gap", "oob",
)  # fmt: skip
"""Everything a world's next steps depend on (its generator aside)."""

NUM_ACTIONS = 4
FIRST_SEGMENTS = (1, 4, 8)
"""Steps the first action is held before the second takes over (a turn away, then straight)."""


def plans(horizon: int) -> np.ndarray:
    """[P, horizon] action sequences "a0 for j steps, then a1", first action major.

    P = 4 x len(FIRST_SEGMENTS) x 4 (48); the same first action's plans are contiguous."""
    out = [[a0] * min(j, horizon) + [a1] * max(horizon - j, 0)
           for a0 in range(NUM_ACTIONS) for j in FIRST_SEGMENTS for a1 in range(NUM_ACTIONS)]
    return np.array(out, dtype=np.int64)

TERMINAL_ROOM = 0.4
"""m: clearance beyond this at the horizon's end earns nothing more."""
TERMINAL_CHASER = 1.0
"""m: a chaser farther than this at the horizon's end counts as this far."""
TIE_BREAK = np.array([0.0, 3e-6, 2e-6, 1e-6])
"""Added to the first actions' values: FORWARD > FORWARD_LEFT > FORWARD_RIGHT > STOP."""


class Oracle:
    """Receding-horizon search over the primitives in the env's own worlds.

    Args:
        env: a `VectorMicrobotEnv` (its `worlds` are read, never changed).
        horizon: steps looked ahead (20 = 4 s at 5 Hz).
        samples: sampled chaser continuations per plan.
        aggregate: "mean" (expected score) or "worst" (worst sampled score).
        seed: seeds the oracle's own generator (the rollouts' chaser draws).
        distance_weight: score per metre travelled (the reward per step is 1): 30 makes a
            forward step (0.04 m, 1.2) worth more than a step at a safe distance, so the oracle
            does not park in front of a wall to collect alpha (it maximizes distance).
        collision_cost: extra score lost by a collision at the first step of the horizon
            (scaled down linearly to half of it at the last).
        terminal_weight: score per metre of room (up to TERMINAL_ROOM) and of distance to the
            nearest chaser (up to TERMINAL_CHASER) at the horizon's end, for rollouts alive then;
            off by default (20 measured worse: 6 and 5 collisions in 10 nominal episodes, seed
            123, against 2 without).
    """

    def __init__(self, env: Any, horizon: int = 20, samples: int = 3, aggregate: str = "worst",
                 seed: int = 0, distance_weight: float = 30.0,
                 collision_cost: float = 100.0, terminal_weight: float = 0.0) -> None:
        if not hasattr(env, "worlds"):
            raise ValueError("the oracle reads the simulator's worlds: give it a "
                             "navhd_sim VectorMicrobotEnv")
        if aggregate not in ("mean", "worst"):
            raise ValueError(f"aggregate must be 'mean' or 'worst', got {aggregate!r}")
        if horizon < 1 or samples < 1:
            raise ValueError(f"horizon and samples must be >= 1, got {horizon}, {samples}")
        self.env, self.horizon, self.samples, self.aggregate = env, horizon, samples, aggregate
        self.distance_weight, self.collision_cost = distance_weight, collision_cost
        self.terminal_weight = terminal_weight
        self.rng = np.random.default_rng(seed)
        self.plans = plans(horizon)
        self._rollouts: dict[tuple[Any, int], Worlds] = {}

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions [E] for the env's current states (`obs` only gives E; the state is read)."""
        sources = _sources(self.env.worlds)
        if len(sources) != len(obs):
            raise ValueError(f"{len(obs)} observations for {len(sources)} worlds")
        actions = np.empty(len(sources), dtype=np.int64)
        groups: dict[int, list[int]] = {}
        for i, (world, _) in enumerate(sources):
            groups.setdefault(id(world.cfg), []).append(i)
        for rows in groups.values():
            actions[rows] = self._plan([sources[i] for i in rows])
        return actions

    def _plan(self, sources: list[tuple[Worlds, int]]) -> np.ndarray:
        num_plans = len(self.plans)
        m, per = len(sources), num_plans * self.samples
        sim = self._rollout_worlds(sources[0][0], m * per)
        for name in STATE_FIELDS:
            stacked = np.stack([getattr(w, name)[row] for w, row in sources])
            getattr(sim, name)[...] = np.repeat(stacked, per, axis=0)
        score = self._roll(sim).reshape(m, num_plans, self.samples)
        plan_value = score.mean(axis=2) if self.aggregate == "mean" else score.min(axis=2)
        first = plan_value.reshape(m, NUM_ACTIONS, -1).max(axis=2)
        return np.argmax(first + TIE_BREAK, axis=1)

    def _roll(self, sim: Worlds) -> np.ndarray:
        """Score [rows] of each row's plan (rows are plan-major within a world)."""
        n, cfg = sim.n, sim.cfg
        num_plans = len(self.plans)
        plan_rows = np.tile(np.repeat(np.arange(num_plans), self.samples),
                            n // (num_plans * self.samples))
        sequences = self.plans[plan_rows]  # [rows, horizon]
        alive = np.ones(n, dtype=bool)
        score = np.zeros(n)
        for t in range(self.horizon):
            acts = sequences[:, t]
            before = sim.distance.copy()
            effective = sim.wheel_command(sim.action_wheels[acts])
            sim.update_chasers(self.rng)
            collided, out = sim.move_kinematic(effective)
            sim.steps += 1
            reward, _, _, collision, oob = sim.outcome(collided, out)
            hit = alive & (collision | oob)
            score += np.where(alive, reward + self.distance_weight * (sim.distance - before), 0.0)
            score -= hit * self.collision_cost * (1.0 - 0.5 * t / self.horizon)
            alive &= ~hit
            if not cfg.terminate_on_collision:
                alive[:] = True
        return score + np.where(alive, self._terminal_value(sim), 0.0)

    def _terminal_value(self, sim: Worlds) -> np.ndarray:
        """What the horizon cannot see, as a heuristic: room around the robot at its end, and
        the nearest chaser's distance (a corner with a chaser closing in is lost later)."""
        room = np.minimum(sim.gap, TERMINAL_ROOM)
        if sim.cfg.num_chasers:
            d = np.linalg.norm(sim.chaser_xy - sim.pose[:, None, :2], axis=2).min(axis=1)
            away = np.minimum(d, TERMINAL_CHASER)
        else:
            away = np.full(sim.n, TERMINAL_CHASER)
        return self.terminal_weight * (room + away)

    def _rollout_worlds(self, like: Worlds, n: int) -> Worlds:
        """A Worlds of n rows with `like`'s config, kept for the next step of the same config."""
        key = (like.cfg, n)  # by value: ids of dropped configs are reused
        sim = self._rollouts.get(key)
        if sim is None:
            if len(self._rollouts) > 64:  # randomized worlds: a config per episode
                self._rollouts.clear()
            sim = Worlds(like.cfg, like.layout, n)
            self._rollouts[key] = sim
        return sim


def _sources(worlds: Any) -> list[tuple[Worlds, int]]:
    """(world, row) of each sub-env: rows of one Worlds, or the one-worlds of a randomized env."""
    if isinstance(worlds, Worlds):
        return [(worlds, i) for i in range(worlds.n)]
    return [(w, 0) for w in worlds.worlds]
