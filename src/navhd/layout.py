"""Where the ultrasound sensors sit on the robot, and the ONE mapping from metres to model inputs.

Frames follow REP 103: the robot's base frame has x forward, y left, yaw counter-clockwise from x.

The default layout copies the paper's robot (section IV-A): eight MaxBotix MB1010 LV-MaxSonar-EZ1
sensors, on the four corners and the four sides of the micro:bot's footprint
(`profiles.ROBOT_LENGTH` x `profiles.ROBOT_WIDTH`), each facing outwards.

MB1010 beam model (chosen, stated here so that it can be argued with):
- range: the datasheet's "ranges from 6 inches out to 254 inches": min 0.1524 m, max 6.4516 m;
  nearer objects read as 6 inches on the real sensor, which REP 117 calls "too close" (-Inf).
- beam: MaxBotix publishes beam *plots* per target size, not an angle. For dowels of a few cm to a
  person at 1-3 m the EZ1 plot is roughly 30-40 degrees wide; we take a 2-D sector of full angle
  `MB1010_FOV` = 0.6 rad (34 degrees) with a hard edge. The real lobe is soft, narrows with range
  and for small targets; that modelling error is not quantified here (it needs the real sensor).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from navhd import robot

MB1010_MIN_RANGE = 6 * 0.0254  # m
MB1010_MAX_RANGE = 254 * 0.0254  # m
MB1010_FOV = 0.6  # rad, full angle
MB1010_RESOLUTION = 0.0254  # m, one inch
MAX_SENSORS = 128  # navhd_msgs/SensorLayout.MAX_SENSORS

# The micro:bot footprint the default layout is built on (navhd.robot).
DEFAULT_ROBOT_LENGTH = robot.ROBOT_LENGTH
DEFAULT_ROBOT_WIDTH = robot.ROBOT_WIDTH


@dataclass(frozen=True)
class SensorSpec:
    """One range sensor in the robot's base frame (metres, radians; REP 103).

    Attributes:
        frame_id: TF frame name, also the `range/<frame_id>` topic; unique within a layout.
        x, y: origin of the beam in the base frame, m.
        yaw: direction of the beam axis, rad, counter-clockwise from x.
        fov: full angle of the beam, rad, in (0, pi).
        min_range, max_range: m; nearer is "too close" (-Inf), farther is "no echo" (+Inf).
    """

    frame_id: str
    x: float
    y: float
    yaw: float
    fov: float = MB1010_FOV
    min_range: float = MB1010_MIN_RANGE
    max_range: float = MB1010_MAX_RANGE

    def __post_init__(self) -> None:
        names = ("x", "y", "yaw", "fov", "min_range", "max_range")
        values = tuple(getattr(self, n) for n in names)
        if not all(isinstance(v, numbers.Real) and math.isfinite(v) for v in values):
            raise ValueError(
                f"sensor {self.frame_id!r}: every number must be finite, got {values}"
            )
        for name, value in zip(names, values, strict=True):
            object.__setattr__(self, name, float(value))  # numpy scalars -> plain floats
        if not self.frame_id or not isinstance(self.frame_id, str):
            raise ValueError("sensor frame_id must be a non-empty string")
        if not 0.0 < self.fov < math.pi:
            raise ValueError(
                f"sensor {self.frame_id!r}: fov must be in (0, pi) rad, got {self.fov}"
            )
        if not 0.0 <= self.min_range < self.max_range:
            raise ValueError(
                f"sensor {self.frame_id!r}: need 0 <= min_range < max_range, "
                f"got {self.min_range}, {self.max_range}"
            )


@dataclass(frozen=True)
class SensorLayout:
    """An ordered set of sensors: the order of every range array and observation.

    Args:
        sensors: 1 to MAX_SENSORS sensors with unique frame ids.
        version: bumps whenever the layout changes (navhd_msgs/SensorLayout.version).
    """

    sensors: tuple[SensorSpec, ...]
    version: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "sensors", tuple(self.sensors))
        if not 1 <= len(self.sensors) <= MAX_SENSORS:
            raise ValueError(f"a layout has 1 to {MAX_SENSORS} sensors, got {len(self.sensors)}")
        if not all(isinstance(s, SensorSpec) for s in self.sensors):
            raise TypeError("SensorLayout.sensors must hold SensorSpec items")
        ids = [s.frame_id for s in self.sensors]
        if len(set(ids)) != len(ids):
            raise ValueError(f"sensor frame ids must be unique, got {ids}")
        if not isinstance(self.version, int) or self.version < 0:
            raise ValueError(f"layout version must be a non-negative int, got {self.version!r}")

    def __len__(self) -> int:
        return len(self.sensors)

    def as_arrays(self) -> dict[str, np.ndarray]:
        """Per-sensor float64 arrays of shape [d]: x, y, yaw, fov, min_range, max_range."""
        fields = ("x", "y", "yaw", "fov", "min_range", "max_range")
        return {
            f: np.array([getattr(s, f) for s in self.sensors], dtype=np.float64) for f in fields
        }

    @property
    def frame_ids(self) -> tuple[str, ...]:
        return tuple(s.frame_id for s in self.sensors)

    def to_dict(self) -> dict:
        return {
            "version": self.version,
            "sensors": [
                {
                    "frame_id": s.frame_id,
                    "x": s.x,
                    "y": s.y,
                    "yaw": s.yaw,
                    "fov": s.fov,
                    "min_range": s.min_range,
                    "max_range": s.max_range,
                }
                for s in self.sensors
            ],
        }

    @classmethod
    def from_dict(cls, data: dict) -> SensorLayout:
        if not isinstance(data, dict) or "sensors" not in data:
            raise ValueError("a layout document needs a 'sensors' list")
        if not isinstance(data["sensors"], list):
            raise ValueError("'sensors' must be a list")
        sensors = []
        for i, item in enumerate(data["sensors"]):
            if not isinstance(item, dict):
                raise ValueError(f"sensor #{i} must be a mapping, got {item!r}")
            unknown = set(item) - {"frame_id", "x", "y", "yaw", "fov", "min_range", "max_range"}
            if unknown:
                raise ValueError(f"sensor #{i}: unknown keys {sorted(unknown)}")
            try:
                sensors.append(SensorSpec(**item))
            except TypeError as err:
                raise ValueError(f"sensor #{i}: {err}") from err
        return cls(tuple(sensors), version=int(data.get("version", 1)))


def _outward_sensors(points: Iterable[tuple[str, float, float, float]], **beam) -> tuple:
    return tuple(SensorSpec(name, x, y, yaw, **beam) for name, x, y, yaw in points)


def default_layout(
    length: float = DEFAULT_ROBOT_LENGTH, width: float = DEFAULT_ROBOT_WIDTH, **beam: float
) -> SensorLayout:
    """The paper's eight MB1010s: four sides then four corners, each facing outwards.

    Order: front, left, rear, right, front-left, rear-left, rear-right, front-right.
    `beam` overrides fov / min_range / max_range of every sensor.
    """
    hx, hy = length / 2, width / 2
    q = math.pi / 4
    points = [
        ("sonar_front", hx, 0.0, 0.0),
        ("sonar_left", 0.0, hy, 2 * q),
        ("sonar_rear", -hx, 0.0, 4 * q),
        ("sonar_right", 0.0, -hy, -2 * q),
        ("sonar_front_left", hx, hy, q),
        ("sonar_rear_left", -hx, hy, 3 * q),
        ("sonar_rear_right", -hx, -hy, -3 * q),
        ("sonar_front_right", hx, -hy, -q),
    ]
    return SensorLayout(_outward_sensors(points, **beam))


def ring_layout(
    n: int,
    length: float = DEFAULT_ROBOT_LENGTH,
    width: float = DEFAULT_ROBOT_WIDTH,
    **beam: float,
) -> SensorLayout:
    """`n` sensors at equal yaw steps (sensor 0 faces forward), on the footprint's boundary.

    Each sensor sits where its beam axis, cast from the robot's centre, leaves the rectangle.
    `beam` overrides fov / min_range / max_range (narrow beams suit large n, e.g. 2*pi/n).
    """
    if not isinstance(n, int) or not 1 <= n <= MAX_SENSORS:
        raise ValueError(f"ring_layout needs 1 <= n <= {MAX_SENSORS}, got {n!r}")
    hx, hy = length / 2, width / 2
    points = []
    for i in range(n):
        yaw = math.remainder(2 * math.pi * i / n, 2 * math.pi)
        c, s = math.cos(yaw), math.sin(yaw)
        scale = min(
            hx / abs(c) if abs(c) > 1e-12 else math.inf,
            hy / abs(s) if abs(s) > 1e-12 else math.inf,
        )
        points.append((f"sonar_{i}", c * scale, s * scale, yaw))
    return SensorLayout(_outward_sensors(points, **beam))


def save_layout(layout: SensorLayout, path: str | Path) -> None:
    """Write `layout` as YAML (the same keys as navhd_msgs/SensorInfo)."""
    import yaml

    Path(path).write_text(yaml.safe_dump(layout.to_dict(), sort_keys=False))


def load_layout(path: str | Path) -> SensorLayout:
    """Read a layout written by `save_layout`; a malformed file raises ValueError."""
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as err:
        raise ValueError(f"{path}: not valid YAML: {err}") from err
    try:
        return SensorLayout.from_dict(data)
    except (ValueError, TypeError) as err:
        raise ValueError(f"{path}: {err}") from err


def normalize(ranges_m: np.ndarray, layout: SensorLayout | np.ndarray) -> np.ndarray:
    """Map REP 117 ranges in metres to model inputs in [0, 1].

    +Inf (no echo) -> 1.0, -Inf (too close) -> 0.0, finite r -> clip(r / max_range, 0, 1);
    NaN stays NaN (the caller decides what an invalid reading means).

    Args:
        ranges_m: float array [..., d] in layout order.
        layout: the layout, or its max_range array [d].

    Shapes:
        ranges_m [d] or [N, d] -> float32 of the same shape.
    """
    max_range = layout if isinstance(layout, np.ndarray) else layout.as_arrays()["max_range"]
    r = np.asarray(ranges_m, dtype=np.float64)
    if r.shape[-1:] != max_range.shape:
        raise ValueError(f"ranges have {r.shape[-1:]} sensors, the layout has {max_range.shape}")
    # clip maps +Inf to 1 and -Inf to 0 and keeps NaN, which is exactly REP 117's mapping.
    return np.clip(r / max_range, 0.0, 1.0).astype(np.float32)
