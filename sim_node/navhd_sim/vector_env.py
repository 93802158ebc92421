"""`VectorMicrobotEnv`: N worlds stepped at once with numpy, for training throughput.

The choice: rather than N pymunk spaces (or a process per env), one `world.Worlds` of N arenas
runs every rule (resets, chasers, sensor cones, noise, reward, termination) as array code, and
moves robots and chasers with the closed-form kinematics (`physics="kinematic"`). It is the same
code the single env runs; what the vector env lacks is pymunk's contact response (pushing,
sliding), which only matters after the contact that ends the episode. A one-world vector env and
`MicrobotEnv(physics="kinematic")` with the same seed give identical episodes (tested); the
pymunk single env agrees with them to 1e-6 m until a contact, and within stated bounds through it
(sim_node/test/test_motion_equivalence.py).

Randomness: one Generator for all N worlds, from `reset(seed=...)`. Sub-env i is therefore not
the single env seeded with seed + i; the whole batch is reproducible from its seed.

Domain randomization: a profile whose extras carry "randomize" (`randomized`) runs
`randomize.RandomizedWorlds`, a world per sub-env whose parameters are drawn anew at each of its
resets from the same Generator.

Autoreset: Gymnasium's NEXT_STEP mode: the step after a sub-env ends resets it (its action is
ignored; reward 0, terminated = truncated = False) and returns the first observation.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from navhd.layout import SensorLayout, default_layout

from .profiles import SimConfig, get_profile
from .randomize import RandomizedWorlds
from .world import OneWorld, Worlds

# infos' keys; each also comes with its "_key" mask.
_INFO_KEYS = (
    "distance", "collision", "out_of_bounds", "min_range", "clearance", "ranges_m", "pose",
    "steps",
)  # fmt: skip


class VectorMicrobotEnv(VectorEnv):
    """`num_envs` MicrobotEnv worlds in one batched, kinematic simulation.

    Args:
        num_envs: N >= 1.
        profile: a profile name or SimConfig; overrides: SimConfig fields.
        layout: SensorLayout (default: the eight MB1010s).
        seed: seeds the generator now (reset(seed=...) re-seeds it).

    Shapes: obs [N, d] float32; rewards [N] float64; terminated, truncated [N] bool. infos hold
    arrays [N] (or [N, d] / [N, 3]) under the MicrobotEnv keys, each with its "_key" mask.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int,
        profile: str | SimConfig = "nominal",
        layout: SensorLayout | None = None,
        seed: int | None = None,
        **overrides: Any,
    ) -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        self.config = get_profile(profile, **overrides)
        cfg = self.config
        self.layout = layout or default_layout(cfg.robot_length, cfg.robot_width)
        self.num_envs = num_envs
        self.dt = cfg.dt
        d = len(self.layout)
        self.single_observation_space = spaces.Box(0.0, 1.0, (d,), np.float32)
        self.single_action_space = spaces.Discrete(4)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        # One world steps in plain floats (OneWorld: the same rules, ~3x faster at n = 1).
        self.worlds: Worlds | RandomizedWorlds
        if cfg.extras.get("randomize"):  # a world per sub-env, new parameters each episode
            self.worlds = RandomizedWorlds(cfg, self.layout, num_envs)
        elif num_envs == 1:
            self.worlds = OneWorld(cfg, self.layout)
        else:
            self.worlds = Worlds(cfg, self.layout, num_envs)
        self._rng = np.random.default_rng(seed)
        self._np_random_seed = seed
        self._needs_reset = np.zeros(num_envs, dtype=bool)
        self._started = False
        self._mask = np.ones(num_envs, dtype=bool)
        self._info_masks = {f"_{k}": self._mask for k in _INFO_KEYS}
        # step() passes the profile's wheel speeds on unchecked when they are all finite.
        self._actions_finite = bool(np.isfinite(self.worlds.action_wheels).all())

    @property
    def np_random(self) -> np.random.Generator:
        return self._rng

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        self._rng = value

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict]:
        """Reset every sub-env, or those in options["reset_mask"] ([N] bool)."""
        if seed is not None:
            if not isinstance(seed, int | np.integer):
                raise ValueError(f"VectorMicrobotEnv takes one int seed, got {seed!r}")
            self._rng = np.random.default_rng(int(seed))
            self._np_random_seed = int(seed)
        mask = np.ones(self.num_envs, dtype=bool)
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool)
            if mask.shape != (self.num_envs,):
                raise ValueError(f"reset_mask must have shape ({self.num_envs},)")
        self.worlds.reset(np.flatnonzero(mask), self._rng)
        self._needs_reset[mask] = False
        self._started = True
        zeros = np.zeros(self.num_envs, dtype=bool)
        return self.worlds.observation(), self._infos(zeros, zeros)

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        acts = np.asarray(actions)
        if acts.shape != (self.num_envs,) or acts.dtype.kind not in "iu":
            raise ValueError(f"actions must be ints of shape ({self.num_envs},), got {acts!r}")
        if acts.astype(np.uint64).max() > 3:  # negative actions wrap to huge values
            raise ValueError(f"actions must be in 0..3, got {acts}")
        wheels = self.worlds.action_wheels[acts]
        return self._step(wheels) if self._actions_finite else self.step_wheels(wheels)

    def step_wheels(
        self, wheels: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Step with explicit (v_left, v_right) [N, 2] m/s instead of actions."""
        wheels = np.asarray(wheels, dtype=np.float64)
        if wheels.shape != (self.num_envs, 2) or not np.isfinite(wheels).all():
            raise ValueError(f"wheels must be finite with shape ({self.num_envs}, 2)")
        return self._step(wheels)

    def _step(
        self, wheels: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """step_wheels() on checked wheel speeds [N, 2]."""
        w = self.worlds
        resetting = self._needs_reset
        num_resetting = np.count_nonzero(resetting)
        if num_resetting == self.num_envs:
            reward = np.zeros(self.num_envs)
            terminated = truncated = collision = out = np.zeros(self.num_envs, dtype=bool)
        else:
            reward, terminated, truncated, collision, out = w.step_kinematic(wheels, self._rng)
        if num_resetting:
            idx = np.flatnonzero(resetting)
            w.reset(idx, self._rng)
            reward[idx] = 0.0
            terminated = terminated.copy()
            truncated = truncated.copy()
            collision, out = collision.copy(), out.copy()
            terminated[idx] = truncated[idx] = collision[idx] = out[idx] = False
        self._needs_reset = terminated | truncated
        return w.observation(), reward, terminated, truncated, self._infos(collision, out)

    def _infos(self, collision: np.ndarray, out: np.ndarray) -> dict:
        w = self.worlds
        infos = {
            "distance": w.distance.copy(),
            "collision": collision,
            "out_of_bounds": out,
            "min_range": np.minimum.reduce(w.true_dist, axis=1),
            "clearance": w.gap.copy(),
            "ranges_m": w.ranges_m.astype(np.float32),
            "pose": w.pose.copy(),
            "steps": w.steps.copy(),
        }
        infos.update(self._info_masks)  # each "_key" mask: every sub-env has every key
        return infos

    def close_extras(self, **kwargs: Any) -> None:
        pass
