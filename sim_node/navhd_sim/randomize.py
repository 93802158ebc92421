"""Domain randomization: every episode of the `randomized` profile runs in a world of its own.

At each reset of a sub-env, `sample_config` draws the profile parameters below from the episode's
generator (the vector env's one Generator, so a seed repeats every world), and the sub-env's
`OneWorld` is rebuilt with them. The ranges bracket `nominal` and `field` (both lie inside them)
and stop short of the held-out profiles' values where those are meant as extrapolation
(docs/ROBUST.md says which).

| parameter                    | draw                         | nominal | field  |
|------------------------------|------------------------------|---------|--------|
| arena_width, arena_height    | uniform [2.2, 3.2] m, each   | 2.67    | 2.4, 3 |
| num_static (pillars)         | integer 0..3                 | 0       | 2      |
| range_noise_std              | uniform [0, 0.04] m          | 0       | 0.02   |
| range_noise_rel              | uniform [0, 0.02] per m      | 0       | 0.01   |
| range_quantum                | 0 or 0.0254 m, half each     | 0       | 0.0254 |
| missed_echo_prob             | uniform [0, 0.10]            | 0       | 0.05   |
| spurious_prob                | uniform [0, 0.05]            | 0       | 0.02   |
| control_latency              | integer 0..2 frames          | 0       | 1      |
| left_gain, right_gain        | uniform [0.85, 1.0], each    | 1, 1    | 0.9, 1 |
| walk_speed                   | uniform [0.08, 0.16] m/s     | 0.10    | 0.15   |
| chase_speed                  | uniform [0.12, 0.22] m/s     | 0.15    | 0.20   |
| lead_time                    | uniform [0, 0.8] s           | 0       | 0.6    |
| pause_prob                   | uniform [0.03, 0.10]         | 0.05    | 0.08   |

Why one `OneWorld` per sub-env rather than per-row arrays inside `Worlds`: the arena's size, the
pillar count and the latency fix array shapes and the sensor model, so a batch of differing
worlds would need padding and masks in every rule; a list of one-worlds runs the very rules the
single env runs, at about 1.4x the batched step's cost for 8 envs (measured: VectorMicrobotEnv
n = 8, nominal, 1.16 ms batched against 8 x 0.21 ms one-worlds, load ~10 on 2 cores).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from navhd.layout import SensorLayout

from .profiles import SimConfig
from .world import OneWorld

UNIFORM: dict[str, tuple[float, float]] = {
    "arena_width": (2.2, 3.2),
    "arena_height": (2.2, 3.2),
    "range_noise_std": (0.0, 0.04),
    "range_noise_rel": (0.0, 0.02),
    "missed_echo_prob": (0.0, 0.10),
    "spurious_prob": (0.0, 0.05),
    "left_gain": (0.85, 1.0),
    "right_gain": (0.85, 1.0),
    "walk_speed": (0.08, 0.16),
    "chase_speed": (0.12, 0.22),
    "lead_time": (0.0, 0.8),
    "pause_prob": (0.03, 0.10),
}
"""Continuous parameters: uniform in [lo, hi]."""

INTEGERS: dict[str, tuple[int, int]] = {"num_static": (0, 3), "control_latency": (0, 2)}
"""Integer parameters: uniform in lo..hi inclusive."""

CHOICES: dict[str, tuple[float, ...]] = {"range_quantum": (0.0, 0.0254)}
"""Discrete parameters: one of the values, equally likely."""

RANDOMIZED_FIELDS = (*UNIFORM, *INTEGERS, *CHOICES)


def sample_config(base: SimConfig, rng: np.random.Generator) -> SimConfig:
    """`base` with every randomized parameter drawn once from `rng` (a fixed number of draws,
    in a fixed order, so the stream after it depends on the seed only)."""
    values: dict[str, Any] = {}
    u = rng.random(len(UNIFORM) + len(INTEGERS) + len(CHOICES))
    for j, (name, (lo, hi)) in enumerate(UNIFORM.items()):
        values[name] = float(lo + (hi - lo) * u[j])
    offset = len(UNIFORM)
    for j, (name, (lo_i, hi_i)) in enumerate(INTEGERS.items()):
        values[name] = int(lo_i + min(int(u[offset + j] * (hi_i - lo_i + 1)), hi_i - lo_i))
    offset += len(INTEGERS)
    for j, (name, options) in enumerate(CHOICES.items()):
        values[name] = options[min(int(u[offset + j] * len(options)), len(options) - 1)]
    return dataclasses.replace(base, **values)


class RandomizedWorlds:
    """`n` one-worlds, each rebuilt with a freshly sampled SimConfig at its reset.

    Offers what VectorMicrobotEnv reads of a `Worlds` (reset, step_kinematic, observation, the
    per-world arrays), stacked from the one-worlds. `configs[i]` is the world i's current
    episode's parameters.
    """

    def __init__(self, base: SimConfig, layout: SensorLayout, n: int) -> None:
        if n < 1:
            raise ValueError(f"need at least one world, got {n}")
        self.base, self.layout, self.n = base, layout, n
        self.cfg = base
        self.dt = base.dt
        self.action_wheels = np.asarray(base.action_wheels, dtype=np.float64)
        self.worlds = [OneWorld(base, layout) for _ in range(n)]
        self.configs = [base] * n
        self.max_range = self.worlds[0].max_range

    def reset(self, indices: np.ndarray | list[int], rng: np.random.Generator) -> None:
        # `randomized-mix`: one more draw per reset, only when the profile asks for nominal
        # episodes, so `randomized` keeps its stream (and its runs) bit for bit
        nominal_fraction = float(self.base.extras.get("nominal_fraction", 0.0))
        for i in np.asarray(indices, dtype=np.int64).tolist():
            if nominal_fraction > 0.0 and rng.random() < nominal_fraction:
                cfg = self.base
            else:
                cfg = sample_config(self.base, rng)
            world = OneWorld(cfg, self.layout)
            world.reset([0], rng)
            self.worlds[i], self.configs[i] = world, cfg

    def step_kinematic(self, wheels: np.ndarray, rng: np.random.Generator) -> tuple:
        out = [w.step_one(tuple(wh), rng, w.move_kinematic_one)
               for w, wh in zip(self.worlds, wheels.tolist(), strict=True)]
        reward, terminated, truncated, collision, oob = zip(*out, strict=True)
        return (np.array(reward, dtype=np.float64), np.array(terminated, dtype=bool),
                np.array(truncated, dtype=bool), np.array(collision, dtype=bool),
                np.array(oob, dtype=bool))

    def observation(self, idx: np.ndarray | slice = slice(None)) -> np.ndarray:
        return np.stack([w.observation_one() for w in self.worlds])[idx]

    def _stack(self, name: str) -> np.ndarray:
        return np.concatenate([getattr(w, name) for w in self.worlds])

    @property
    def distance(self) -> np.ndarray:
        return self._stack("distance")

    @property
    def true_dist(self) -> np.ndarray:
        return self._stack("true_dist")

    @property
    def gap(self) -> np.ndarray:
        return self._stack("gap")

    @property
    def ranges_m(self) -> np.ndarray:
        return self._stack("ranges_m")

    @property
    def pose(self) -> np.ndarray:
        return self._stack("pose")

    @property
    def steps(self) -> np.ndarray:
        return self._stack("steps")
