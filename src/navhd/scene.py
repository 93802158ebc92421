"""What a viewer shows of the robot's world, ROS-free: the state, its geometry, a text picture.

`SceneState` is filled from topics (the live view `navhd.nodes.viz_node`, teleop's own view) and
drawn by `navhd.foxglove_scene` (Foxglove) or `text_view` (a terminal). Coordinates are the
arena frame (`odom`: a corner of the arena at the origin), metres and radians, REP 103.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from navhd.actions import ACTION_NAMES
from navhd.layout import SensorLayout, SensorSpec

DEFAULT_FOOTPRINT = (0.10, 0.08)  # m (length, width) until the world markers say otherwise
NO_ECHO_REACH = 0.5  # m: a cone with no echo is drawn this long, greyed out
FAN_SEGMENTS = 6  # triangles per sonar cone


@dataclass(frozen=True)
class Disc:
    """A round thing in the arena: a pillar or a chaser. `name` is unique within its kind."""

    name: str
    x: float
    y: float
    r: float


@dataclass
class Counters:
    """Episode bookkeeping from the Transition stream."""

    episode: int = 0
    step: int = 0
    episode_reward: float = 0.0
    total_reward: float = 0.0
    episodes_done: int = 0
    collisions: int = 0  # episodes that ended `terminated` (a collision or leaving the arena)

    def add(self, episode: int, step: int, reward: float, terminated: bool,
            truncated: bool) -> None:
        if episode != self.episode:
            self.episode, self.episode_reward = episode, 0.0
        self.step = step + 1
        self.episode_reward += reward
        self.total_reward += reward
        if terminated or truncated:
            self.episodes_done += 1
            self.collisions += int(terminated)

    def to_dict(self) -> dict[str, float | int]:
        return {"episode": self.episode, "step": self.step,
                "episode_reward": round(self.episode_reward, 3),
                "total_reward": round(self.total_reward, 3),
                "episodes_done": self.episodes_done, "collisions": self.collisions}


@dataclass
class SceneState:
    """The latest of everything a view draws; any part may still be unknown (None / empty)."""

    arena: tuple[float, float] | None = None  # (width, height), m
    walls: bool = True
    obstacles: list[Disc] = field(default_factory=list)
    chasers: list[Disc] = field(default_factory=list)
    chasers_stamp_ns: int = 0
    footprint: tuple[float, float] = DEFAULT_FOOTPRINT
    pose: tuple[float, float, float] | None = None
    pose_stamp_ns: int = 0
    layout: SensorLayout | None = None
    ranges: list[float] | None = None  # REP 117, in the layout's order
    action: int | None = None
    scores: list[float] = field(default_factory=list)
    counters: Counters = field(default_factory=Counters)

    @property
    def action_name(self) -> str:
        return ACTION_NAMES[self.action] if self.action is not None else "-"


def planar_yaw(qz: float, qw: float) -> float:
    """The yaw of a rotation about z only, from its quaternion's z and w."""
    return 2.0 * math.atan2(qz, qw)


def footprint_corners(pose: tuple[float, float, float], length: float,
                      width: float) -> list[tuple[float, float]]:
    """The robot's rectangle in the arena frame, counter-clockwise from front-left."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    hx, hy = length / 2, width / 2
    return [(x + c * a - s * b, y + s * a + c * b)
            for a, b in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))]


def cone_reach(sensor: SensorSpec, reading: float | None) -> float:
    """How far to draw a cone: to the echo, to min_range when too close, else NO_ECHO_REACH."""
    if reading is None or math.isnan(reading) or reading == math.inf:
        return NO_ECHO_REACH
    if reading == -math.inf:
        return max(sensor.min_range, 0.02)
    return max(float(reading), 0.02)


def range_colour(sensor: SensorSpec, reading: float | None) -> tuple[float, float, float, float]:
    """RGBA in [0, 1]: red near, yellow far, translucent grey with no echo / no reading yet."""
    if reading is None or math.isnan(reading) or reading == math.inf:
        return (0.6, 0.6, 0.6, 0.25)
    if reading == -math.inf:
        return (0.9, 0.1, 0.1, 0.6)
    near = 1.0 - min(max(float(reading) / sensor.max_range, 0.0), 1.0)
    return (1.0, 0.85 * (1.0 - near), 0.1, 0.35 + 0.35 * near)


def cone_triangles(pose: tuple[float, float, float], sensor: SensorSpec,
                   reading: float | None) -> list[tuple[float, float]]:
    """A sonar cone as a fan of triangles (3 points each) in the arena frame."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    ox, oy = x + c * sensor.x - s * sensor.y, y + s * sensor.x + c * sensor.y
    axis, reach = th + sensor.yaw, cone_reach(sensor, reading)
    angles = [axis - sensor.fov / 2 + sensor.fov * k / FAN_SEGMENTS
              for k in range(FAN_SEGMENTS + 1)]
    rim = [(ox + reach * math.cos(a), oy + reach * math.sin(a)) for a in angles]
    points: list[tuple[float, float]] = []
    for a, b in zip(rim, rim[1:], strict=False):
        points += [(ox, oy), a, b]
    return points


def text_view(scene: SceneState, cols: int = 60, rows: int = 24) -> list[str]:
    """A top-down picture in `rows` lines of `cols` characters: '#' walls, 'o' pillars,
    digits chasers, the robot an arrow of its heading, '.' where a sonar sees an echo."""
    if cols < 10 or rows < 5:
        raise ValueError(f"a text view needs at least 10 x 5 characters, got {cols} x {rows}")
    width, height = scene.arena or (2.0, 2.0)
    grid = [[" "] * cols for _ in range(rows)]

    def cell(x: float, y: float) -> tuple[int, int] | None:
        col = int(x / width * (cols - 1) + 0.5)
        row = rows - 1 - int(y / height * (rows - 1) + 0.5)
        return (row, col) if 0 <= col < cols and 0 <= row < rows else None

    def put(x: float, y: float, char: str) -> None:
        at = cell(x, y)
        if at is not None:
            grid[at[0]][at[1]] = char

    edge = "#" if scene.walls else ":"
    for c in range(cols):
        grid[0][c] = grid[rows - 1][c] = edge
    for r in range(rows):
        grid[r][0] = grid[r][cols - 1] = edge
    for disc in scene.obstacles:
        _fill_disc(put, disc, "o", width / cols)
    if scene.pose is not None and scene.layout is not None and scene.ranges is not None:
        for sensor, reading in zip(scene.layout.sensors, scene.ranges, strict=False):
            if math.isfinite(reading):  # mark the echo itself
                x, y, th = scene.pose
                a = th + sensor.yaw
                put(x + math.cos(th) * sensor.x - math.sin(th) * sensor.y + reading * math.cos(a),
                    y + math.sin(th) * sensor.x + math.cos(th) * sensor.y + reading * math.sin(a),
                    ".")
    for k, disc in enumerate(scene.chasers):
        _fill_disc(put, disc, str(k % 10), width / cols)
    if scene.pose is not None:
        x, y, th = scene.pose
        put(x, y, ">^<v"[int(((th % (2 * math.pi)) + math.pi / 4) // (math.pi / 2)) % 4])
    return ["".join(row) for row in grid]


def _fill_disc(put, disc: Disc, char: str, step: float) -> None:
    n = max(1, int(disc.r / step))
    for i in range(-n, n + 1):
        for j in range(-n, n + 1):
            if (i * step) ** 2 + (j * step) ** 2 <= disc.r ** 2 + 1e-12:
                put(disc.x + i * step, disc.y + j * step, char)
