"""Named parameter sets of the simulated world: `nominal` (clean), `field` (the zero-shot test),
`randomized` (domain randomization, navhd_sim.randomize) and the held-out test worlds
`heldout-*` (docs/ROBUST.md).

The robot (chosen, not measured on a real kit; its values live in `navhd.robot`, which the robot
side shares):
- SparkFun micro:bot kit = micro:bit v2 + moto:bit carrier on the Shadow Chassis with two 65 mm
  wheels on 140 rpm (at 4.5 V) hobby gear motors. Footprint taken as a 0.165 m x 0.15 m rectangle
  (length along x, width across the wheels); wheel base (track between the wheels' contact lines)
  0.13 m; top wheel speed 140 rpm * pi * 0.065 m = 0.48 m/s, capped at 0.45 m/s. Mass 0.45 kg.
- Motion primitives (`action_wheels`): STOP (0, 0), FORWARD (0.2, 0.2), FORWARD_LEFT (0.06, 0.2),
  FORWARD_RIGHT (0.2, 0.06) m/s as (v_left, v_right): forward 0.2 m/s, turns 0.13 m/s at
  1.08 rad/s (a 0.12 m turning radius).
- Control at the sensor rate, 5 Hz like the robot (the multiplexer polls the MB1010s at 5 Hz).

The chasers stand for the person of the paper's experiment (section V-A): a disc of radius 0.15 m
(a person's feet) that random-walks, then chases the robot with sporadic pauses, then walks again;
one by default, like the experiment (the benchmark and harder curricula use more).

`field` is what the nominal policy has never seen: MB1010-like noise (Gaussian error, 1-inch
quantization, missed echoes reading max range, spurious short echoes), one frame of control
latency, a 10 % weaker left motor, a 2.4 m x 3.0 m arena with two pillars, and a faster chaser
(as fast as the robot) that leads its aim, pauses more and walks less.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from navhd import robot

PHYSICS_BACKENDS = ("pymunk", "kinematic")


@dataclass(frozen=True)
class SimConfig:
    """Every world, robot, sensor-noise, chaser, reward and timing parameter (SI units)."""

    name: str = "nominal"
    """Profile name, for logs."""

    # --- world
    arena_width: float = 2.67
    """m along x; 2.67 m = the paper's 8.76 ft enclosure."""
    arena_height: float = 2.67
    """m along y."""
    walls: bool = True
    """Walled arena: touching a wall is a collision. Without walls the edge is a floor marking:
    crossing it is `out_of_bounds`, and the sensors do not see it."""
    num_static: int = 0
    """Static round obstacles (pillars), placed anew at each reset from the episode's seed."""
    static_radius: tuple[float, float] = (0.05, 0.15)
    """m, uniform range of the pillars' radii."""
    static_gap: float = 0.35
    """m, least free gap between pillars and from pillars to walls (the robot must fit)."""

    # --- robot
    robot_length: float = robot.ROBOT_LENGTH
    """m, footprint along x."""
    robot_width: float = robot.ROBOT_WIDTH
    """m, footprint along y (wheels included)."""
    wheel_base: float = robot.WHEEL_BASE
    """m, distance between the wheels' contact lines."""
    max_wheel_speed: float = robot.MAX_WHEEL_SPEED
    """m/s, commands are clipped to +-this."""
    action_wheels: tuple[tuple[float, float], ...] = robot.ACTION_WHEELS
    """(v_left, v_right) m/s of STOP, FORWARD, FORWARD_LEFT, FORWARD_RIGHT."""
    robot_mass: float = 0.45
    """kg (pymunk backend)."""
    traction: float = 0.8
    """Tyre friction coefficient: the largest force the wheels hold against a push (pymunk)."""
    left_gain: float = 1.0
    """Motor asymmetry: the left wheel runs at left_gain * command."""
    right_gain: float = 1.0
    """Motor asymmetry: the right wheel runs at right_gain * command."""
    control_latency: int = 0
    """Frames between choosing an action and the wheels running it (0 or more)."""
    start_clearance: float = 0.25
    """m, least distance from the robot's footprint to anything at reset."""

    # --- sensors
    range_noise_std: float = 0.0
    """m, Gaussian range error (constant part)."""
    range_noise_rel: float = 0.0
    """Gaussian range error per metre of range."""
    range_quantum: float = 0.0
    """m, reading resolution (MB1010: one inch); 0 = continuous."""
    missed_echo_prob: float = 0.0
    """Per reading, chance of no echo: reads max range (+Inf)."""
    spurious_prob: float = 0.0
    """Per reading, chance of a spurious short echo, uniform in [min_range, spurious_max]."""
    spurious_max: float = 1.0
    """m, farthest spurious echo."""

    # --- chasers
    num_chasers: int = 1
    """Moving obstacles that behave like the person of the experiment (one person there)."""
    chaser_radius: float = 0.15
    """m."""
    chaser_mass: float = 60.0
    """kg (pymunk backend): a person, who is hardly pushed back by the robot."""
    chaser_push: float = 40.0
    """N (pymunk backend), the most force a chaser's legs put into walking: it shoves the robot
    (whose tyres hold traction * m * g = 3.5 N) but does not crush it through a wall."""
    walk_speed: float = 0.1
    """m/s in the random-walk phase."""
    chase_speed: float = 0.15
    """m/s in the chase phase (slower than the robot's 0.2 m/s forward, faster than its turns:
    a policy that runs into corners gets caught)."""
    heading_noise: float = 0.6
    """rad per step, std of the random walk's heading change."""
    walk_steps: tuple[int, int] = (25, 75)
    """Steps of a random-walk phase, uniform integer range (inclusive)."""
    chase_steps: tuple[int, int] = (25, 75)
    """Steps of a chase phase, uniform integer range (inclusive)."""
    pause_prob: float = 0.05
    """Per step of a chase phase, chance of a pause."""
    pause_steps: tuple[int, int] = (5, 15)
    """Steps of a pause, uniform integer range (inclusive)."""
    lead_time: float = 0.0
    """s; a chaser aims at where the robot will be after lead_time (0 = pure pursuit)."""
    start_in_chase: bool = False
    """Begin every episode in the chase phase (tests, hard curricula)."""
    start_distance: float = 0.8
    """m, least distance from the robot's centre to a chaser's centre at reset."""

    # --- reward, episode
    safe_distance: float = 0.15
    """m; alpha = 1 while the footprint is at least this far from every wall and obstacle."""
    alive_reward: float = 1.0
    """Reward per step at a safe distance (the paper's alpha)."""
    collision_penalty: float = 100.0
    """Subtracted on a collision or on leaving the arena (the paper's 100 beta)."""
    terminate_on_collision: bool = True
    """A collision or leaving the arena ends the episode (the paper's task)."""
    max_steps: int = 1000
    """Truncation: steps per episode (200 s at 5 Hz)."""

    # --- timing, physics
    control_rate: float = 5.0
    """Hz; one env step per sensor frame."""
    substeps: int = 2
    """Physics steps per control step (collisions are checked at each)."""
    contact_substeps: int = 4
    """pymunk steps per substep when collisions do not end the episode: a chaser shoving the
    robot into a wall needs the finer step (penetration ~5 mm instead of ~5 cm). With
    terminate_on_collision the first touch ends the episode and the coarse step is exact."""
    physics: str = "pymunk"
    """Single env backend: "pymunk" (rigid bodies, friction, pushing) or "kinematic" (the closed
    form the vector env uses). The vector env is always kinematic."""

    extras: dict = field(default_factory=dict, compare=False, hash=False)
    """Free-form notes carried with the profile (not used by the simulator)."""

    def __post_init__(self) -> None:
        problems = []
        positive = (
            "arena_width", "arena_height", "robot_length", "robot_width", "wheel_base",
            "max_wheel_speed", "robot_mass", "chaser_radius", "chaser_mass", "chaser_push",
            "control_rate",
        )  # fmt: skip
        non_negative = (
            "traction", "left_gain", "right_gain", "start_clearance", "range_noise_std",
            "range_noise_rel", "range_quantum", "spurious_max", "walk_speed", "chase_speed",
            "heading_noise", "lead_time", "start_distance", "safe_distance", "static_gap",
            "collision_penalty",
        )  # fmt: skip
        for name in positive + non_negative + ("alive_reward",):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value):
                problems.append(f"{name} must be a finite number, got {value!r}")
            elif name in positive and value <= 0:
                problems.append(f"{name} must be > 0, got {value}")
            elif name in non_negative and value < 0:
                problems.append(f"{name} must be >= 0, got {value}")
        for name in ("missed_echo_prob", "spurious_prob", "pause_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                problems.append(f"{name} must be in [0, 1], got {getattr(self, name)}")
        for name in ("num_static", "num_chasers", "control_latency"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 0:
                problems.append(f"{name} must be an int >= 0, got {getattr(self, name)!r}")
        for name in ("max_steps", "substeps", "contact_substeps"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                problems.append(f"{name} must be an int >= 1, got {getattr(self, name)!r}")
        for name in ("walk_steps", "chase_steps", "pause_steps"):
            lo_hi = getattr(self, name)
            if (
                len(lo_hi) != 2
                or not all(isinstance(v, int) for v in lo_hi)
                or not (1 <= lo_hi[0] <= lo_hi[1])
            ):
                problems.append(f"{name} must be (lo, hi) ints with 1 <= lo <= hi, got {lo_hi!r}")
        lo, hi = self.static_radius
        if not 0 < lo <= hi:
            problems.append(f"static_radius must be (lo, hi) with 0 < lo <= hi, got {(lo, hi)}")
        if len(self.action_wheels) != 4 or any(len(w) != 2 for w in self.action_wheels):
            problems.append("action_wheels must hold 4 (v_left, v_right) pairs")
        if self.physics not in PHYSICS_BACKENDS:
            problems.append(f"physics must be one of {PHYSICS_BACKENDS}, got {self.physics!r}")
        if self.robot_length > min(self.arena_width, self.arena_height) / 2:
            problems.append("the arena is too small for the robot")
        if problems:
            raise ValueError(f"invalid SimConfig {self.name!r}: " + "; ".join(problems))

    @property
    def dt(self) -> float:
        """s per env step."""
        return 1.0 / self.control_rate

    @property
    def has_noise(self) -> bool:
        return bool(
            self.range_noise_std or self.range_noise_rel or self.range_quantum
            or self.missed_echo_prob or self.spurious_prob
        )  # fmt: skip


NOMINAL = SimConfig()

FIELD = dataclasses.replace(
    NOMINAL,
    name="field",
    arena_width=2.4,
    arena_height=3.0,
    num_static=2,
    left_gain=0.9,
    control_latency=1,
    range_noise_std=0.02,
    range_noise_rel=0.01,
    range_quantum=0.0254,
    missed_echo_prob=0.05,
    spurious_prob=0.02,
    spurious_max=1.0,
    walk_speed=0.15,
    chase_speed=0.2,
    heading_noise=0.8,
    walk_steps=(10, 40),
    chase_steps=(30, 90),
    pause_prob=0.08,
    pause_steps=(2, 15),
    lead_time=0.6,
)

RANDOMIZED = dataclasses.replace(NOMINAL, name="randomized", extras={"randomize": True})
"""Domain randomization (vector env only): each episode draws its arena, pillars, sonar noise,
latency, motor gains and chaser behaviour from the ranges in `navhd_sim.randomize`; the other
fields are nominal's."""

RANDOMIZED_MIX = dataclasses.replace(
    NOMINAL, name="randomized-mix", extras={"randomize": True, "nominal_fraction": 0.5})
"""`randomized` with half of the episodes in the nominal world (vector env only): each reset
first draws whether the episode is nominal (probability `nominal_fraction`) and only otherwise
draws a randomized world. Measured because the robust recipe's policies, trained in randomized
worlds alone, stop improving after ~1,000 episodes where the paper's keep climbing
(docs/ROBUST.md, "Variants of the robust recipe")."""

# Held-out test worlds (docs/ROBUST.md), fixed before any tuning of the robust recipe: never
# trained on, never used to select a checkpoint; tested with seeds from
# navhd_bringup.experiments.schema.TEST_SEED_BASE. Each leaves the randomization ranges on
# purpose in the fields named in its comment.
_FIELD_NOISE = {"range_noise_std": 0.02, "range_noise_rel": 0.01, "range_quantum": 0.0254}
HELDOUT = {
    # a larger hall with more pillars (arena and pillar count above the training ranges)
    "heldout-wide": dataclasses.replace(
        NOMINAL, name="heldout-wide", arena_width=3.5, arena_height=3.5, num_static=4,
        **_FIELD_NOISE, missed_echo_prob=0.06, spurious_prob=0.03, control_latency=1,
        left_gain=0.95, walk_speed=0.12, chase_speed=0.18, lead_time=0.4),
    # a narrow room, two frames of latency, a weak right motor (arena below the ranges)
    "heldout-tight": dataclasses.replace(
        NOMINAL, name="heldout-tight", arena_width=2.0, arena_height=2.4, num_static=1,
        range_noise_std=0.03, range_noise_rel=0.015, missed_echo_prob=0.08,
        spurious_prob=0.02, control_latency=2, right_gain=0.87, walk_speed=0.1,
        chase_speed=0.17, lead_time=0.8),
    # a chaser faster than the robot's 0.2 m/s, leading hard (chase speed above the ranges)
    "heldout-fast": dataclasses.replace(
        NOMINAL, name="heldout-fast", num_static=2, **_FIELD_NOISE, missed_echo_prob=0.05,
        spurious_prob=0.02, control_latency=1, left_gain=0.9, walk_speed=0.15,
        chase_speed=0.24, lead_time=0.6, pause_prob=0.05),
    # two chasers (training always has one), otherwise inside the ranges
    "heldout-crowd": dataclasses.replace(
        NOMINAL, name="heldout-crowd", arena_width=2.9, arena_height=2.9, num_static=1,
        num_chasers=2, **_FIELD_NOISE, missed_echo_prob=0.04, spurious_prob=0.02,
        control_latency=1, right_gain=0.93, chase_speed=0.16, lead_time=0.3),
}

PROFILES: dict[str, SimConfig] = {"nominal": NOMINAL, "field": FIELD, "randomized": RANDOMIZED,
                                  "randomized-mix": RANDOMIZED_MIX, **HELDOUT}
"""Every named profile; `randomized` and `randomized-mix` run only in the vector env."""


def get_profile(name: str | SimConfig = "nominal", **overrides) -> SimConfig:
    """The named profile with `overrides` applied; unknown names or keys raise ValueError.

    Example: `get_profile("nominal", num_chasers=3, physics="kinematic")`.
    """
    if isinstance(name, SimConfig):
        base = name
    elif name in PROFILES:
        base = PROFILES[name]
    else:
        raise ValueError(f"unknown profile {name!r}; known: {sorted(PROFILES)}")
    known = {f.name for f in dataclasses.fields(SimConfig)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown SimConfig fields {unknown}; known: {sorted(known)}")
    for key in ("static_radius", "walk_steps", "chase_steps", "pause_steps"):
        if key in overrides:
            overrides[key] = tuple(overrides[key])
    if "action_wheels" in overrides:
        overrides["action_wheels"] = tuple(tuple(w) for w in overrides["action_wheels"])
    return dataclasses.replace(base, **overrides)
