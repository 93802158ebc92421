"""Closed-form, batched geometry of the world: sensor cones, footprint clearance, robot motion.

Every function takes a batch of N worlds; the single env calls them with N = 1, so both envs run
the same sensor, reward and termination code.

Sensor model (exact in 2-D, no ray sampling): a beam is the planar sector of half-angle h around
its axis; a reading is the distance from the sensor to the nearest point of any wall or disc that
lies inside the sector. For a disc whose centre is at distance c and angle g off the axis,
let delta = max(g - h, 0): the nearest point of the disc inside the sector lies on the sector's
edge nearest the centre (or straight towards the centre when delta = 0), at
    t = c cos(delta) - sqrt(r^2 - c^2 sin^2(delta))    when c sin(delta) <= r, else no echo.
For a wall of the axis-aligned arena at perpendicular distance D whose normal is g off the axis,
the nearest point of its line inside the sector is at D / cos(delta); using the infinite line is
exact because the sensor is inside the arena (a point of the line beyond the arena's corner is
always farther than the neighbouring wall, which the ray crosses first).
The numerical error is floating point only (< 1e-9 m, tested against dense pymunk ray casts); the
modelling error (a real MB1010 lobe is 3-D and soft-edged) is discussed in layout.py.
"""

from __future__ import annotations

import math

import numpy as np

from navhd.layout import SensorLayout

TWO_PI = 2.0 * math.pi
# Outward normals of the arena walls, in order: x = W (east), y = H (north), x = 0, y = 0.
WALL_NORMALS = np.array([0.0, 0.5 * math.pi, math.pi, -0.5 * math.pi])


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles to [-pi, pi)."""
    return (a + math.pi) % TWO_PI - math.pi


class SensorModel:
    """Noise-free ranges of a sensor layout, for N worlds at once.

    Args:
        layout: the sensors, in the robot's base frame.
        arena: (width, height) of the walled arena with a corner at the origin, or None for no
            walls.
    """

    def __init__(self, layout: SensorLayout, arena: tuple[float, float] | None) -> None:
        arr = layout.as_arrays()
        self.sx, self.sy, self.syaw = arr["x"], arr["y"], arr["yaw"]
        self.half_fov = 0.5 * arr["fov"]
        self.min_range, self.max_range = arr["min_range"], arr["max_range"]
        self.arena = arena
        # Plain floats for the one-world fast path (scalar.py).
        self.scalar_params = list(
            zip(
                self.sx.tolist(), self.sy.tolist(), np.cos(self.syaw).tolist(),
                np.sin(self.syaw).tolist(), np.cos(self.half_fov).tolist(),
                np.sin(self.half_fov).tolist(), strict=True,
            )
        )  # fmt: skip
        self._cos_half, self._sin_half = np.cos(self.half_fov), np.sin(self.half_fov)
        self._pi_minus_yaw = math.pi - self.syaw
        self._affine = self._affine_terms()

    def _affine_terms(self) -> np.ndarray:
        """[5, R * d]: what distances() needs of the pose, as an affine map of (1, x, y, c, s).

        With c, s = cos, sin of the heading, the sensor origins (ox, oy), the walls' distances
        (W - ox, H - oy, ox, oy) and, for each wall, cos and sin of (its normal - beam axis) are
        all affine in (1, x, y, c, s): one matrix product gives the R = 14 rows (2 without
        walls) for every sensor, where numpy's per-call overhead (the cost at small N) would
        otherwise be paid for each of them.
        """
        zero, one = np.zeros_like(self.sx), np.ones_like(self.sx)
        sx, sy = self.sx, self.sy
        rows = [(zero, one, zero, sx, -sy), (zero, zero, one, sy, sx)]  # ox, oy
        if self.arena is not None:
            width, height = self.arena
            rows += [(width * one, -one, zero, -sx, sy), (height * one, zero, -one, -sy, -sx),
                     rows[0], rows[1]]  # fmt: skip
            # normal - axis = phi - theta with phi = normal - yaw:
            # cos = cos(phi) c + sin(phi) s, sin = sin(phi) c - cos(phi) s.
            phi = WALL_NORMALS[:, None] - self.syaw
            rows += [(zero, zero, zero, np.cos(p), np.sin(p)) for p in phi]
            rows += [(zero, zero, zero, np.sin(p), -np.cos(p)) for p in phi]
        return np.array(rows).transpose(1, 0, 2).reshape(5, -1)

    def origins(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sensor origins and beam-axis angles in the world. pose [N, 3] -> three [N, d]."""
        x, y, th = pose[:, 0:1], pose[:, 1:2], pose[:, 2:3]
        c, s = np.cos(th), np.sin(th)
        ox = x + c * self.sx - s * self.sy
        oy = y + s * self.sx + c * self.sy
        return ox, oy, th + self.syaw

    def distances(self, pose: np.ndarray, circles: np.ndarray | None) -> np.ndarray:
        """Distance to the nearest wall or disc inside each sensor's sector (Inf: nothing).

        Shapes:
            pose [N, 3] (x, y, theta); circles [N, M, 3] (x, y, r) or None -> [N, d] float64.
        """
        n, d = pose.shape[0], self.sx.shape[0]
        feat = np.empty((n, 5))
        feat[:, 0] = 1.0
        feat[:, 1:3] = pose[:, :2]
        np.cos(pose[:, 2], out=feat[:, 3])
        np.sin(pose[:, 2], out=feat[:, 4])
        rows = (feat @ self._affine).reshape(n, -1, d)
        ox, oy = rows[:, 0], rows[:, 1]
        if self.arena is not None:
            # [N, 4, d] over the walls (east, north, west, south). Distances <= 0 once the
            # sensor is outside count as 0.
            dist = np.maximum(rows[:, 2:6], 0.0)
            cos_off, sin_off = rows[:, 6:10], np.abs(rows[:, 10:14])
            ch, sh = self._cos_half, self._sin_half
            # cos(delta) = cos(off - h) when off > h, else 1 (the normal is inside the sector).
            cos_d = cos_off * ch + sin_off * sh
            np.copyto(cos_d, 1.0, where=cos_off >= ch)
            # A wall at 90 degrees or more off every ray of the sector is never reached: Inf.
            t = np.divide(dist, cos_d, out=np.full(dist.shape, np.inf), where=cos_d > 1e-12)
            best = np.minimum.reduce(t, axis=1)
        else:
            best = np.full((n, d), np.inf)
        if circles is not None and circles.shape[1]:
            cx = circles[:, None, :, 0] - ox[..., None]
            cy = circles[:, None, :, 1] - oy[..., None]
            r = circles[:, None, :, 2]
            c = np.hypot(cx, cy)
            # off = |wrap(angle - axis)| = |(angle + pi - axis) mod 2 pi - pi|.
            turn = np.arctan2(cy, cx) + (self._pi_minus_yaw - pose[:, 2, None])[..., None]
            off = np.abs(np.remainder(turn, TWO_PI, out=turn) - math.pi)
            delta = np.maximum(off - self.half_fov[:, None], 0.0, out=off)
            along = c * np.cos(delta)
            across = c * np.sin(delta)
            disc = r * r - across * across
            t = along - np.sqrt(np.maximum(disc, 0.0))
            t[(disc < 0.0) | (along <= 0.0)] = np.inf  # the sector's edge misses the disc
            t[c <= r] = 0.0  # the sensor is inside the disc
            np.minimum(best, np.minimum.reduce(t, axis=-1), out=best)
        return best

    def to_rep117(self, dist: np.ndarray) -> np.ndarray:
        """Distances [N, d] -> REP 117: +Inf beyond max_range, -Inf nearer than min_range."""
        out = np.where(dist > self.max_range, np.inf, dist)
        return np.where(out < self.min_range, -np.inf, out)


def apply_sonar_noise(
    dist: np.ndarray, cfg, min_range: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """MB1010-like corruption of true distances [N, d] (profile `field`).

    Draws a fixed number of variates per call (whatever the readings), so the random stream, and
    with it the episode, depends on the seed only.
    """
    shape = dist.shape
    gauss = rng.standard_normal(shape)
    u = rng.random((3,) + shape)
    sigma = cfg.range_noise_std + cfg.range_noise_rel * np.where(np.isfinite(dist), dist, 0.0)
    out = dist + sigma * gauss
    spurious = min_range + u[1] * np.maximum(cfg.spurious_max - min_range, 0.0)
    out = np.where(u[0] < cfg.spurious_prob, np.minimum(spurious, out), out)
    if cfg.range_quantum > 0:  # the sensor reports whole inches, spurious echoes too
        out = np.round(out / cfg.range_quantum) * cfg.range_quantum
    return np.where(u[2] < cfg.missed_echo_prob, np.inf, out)


def clearance(
    pose: np.ndarray,
    length: float,
    width: float,
    arena: tuple[float, float],
    walls: bool,
    circles: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Gap between the footprint and the nearest wall or disc, and whether it left the arena.

    Returns (gap [N] in m, negative when overlapping; out_of_bounds [N] bool). Without walls the
    arena edge is a floor marking: it is not an obstacle, and any corner beyond it is
    out_of_bounds. With walls, out_of_bounds means the centre got outside (only a push through a
    wall can do that).

    The corner nearest a wall is where the footprint's axis-aligned extent ends: half extents
    ex = |cos t| hx + |sin t| hy and ey = |sin t| hx + |cos t| hy about the centre, so the
    corners' distance to the walls is min(x, W - x) - ex and min(y, H - y) - ey, without
    building the four corners.

    Shapes: pose [N, 3]; circles [N, M, 3] or None.
    """
    x, y = pose[:, 0], pose[:, 1]
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    hx, hy = 0.5 * length, 0.5 * width
    ac, as_ = np.abs(c), np.abs(s)
    w, h = arena
    centre_x = np.minimum(x, w - x)  # the centre's distance to the nearer wall, < 0 outside
    centre_y = np.minimum(y, h - y)
    edge = np.minimum(centre_x - (ac * hx + as_ * hy), centre_y - (as_ * hx + ac * hy))
    if walls:
        gap = edge
        out = np.minimum(centre_x, centre_y) < 0.0  # x < 0, x > w, y < 0 or y > h
    else:
        gap = np.full(pose.shape[0], np.inf)
        out = edge < 0.0
    if circles is not None and circles.shape[1]:
        # Disc centres in the robot's frame, then their distance to the rectangle.
        dx = circles[..., 0] - x[:, None]
        dy = circles[..., 1] - y[:, None]
        c, s = c[:, None], s[:, None]
        qx = np.maximum(np.abs(c * dx + s * dy) - hx, 0.0)
        qy = np.maximum(np.abs(c * dy - s * dx) - hy, 0.0)
        gap = np.minimum(gap, np.minimum.reduce(np.hypot(qx, qy) - circles[..., 2], axis=-1))
    return gap, out


def integrate_diff_drive(
    pose: np.ndarray, v_left: np.ndarray, v_right: np.ndarray, wheel_base: float, dt: float
) -> np.ndarray:
    """Exact differential-drive motion over dt at constant wheel speeds (an arc or a line).

    v = (vR + vL) / 2, omega = (vR - vL) / wheel_base; the pose moves along the chord of the arc:
    heading theta + omega dt / 2, length v dt sinc(omega dt / 2).

    Shapes: pose [N, 3]; v_left, v_right [N] -> new pose [N, 3].
    """
    return move_along_chord(pose, *arc_chord(v_left, v_right, wheel_base, dt))


def arc_chord(
    v_left: np.ndarray, v_right: np.ndarray, wheel_base: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """(half the heading change, signed chord length) of `integrate_diff_drive`'s arc, [N] each.

    They depend on the wheel speeds only: substeps at the same speeds share them.
    """
    half = 0.5 * (v_right - v_left) / wheel_base * dt
    # sin(half) / half, 1 on a straight line (what np.sinc computes, without its Python wrapper).
    ratio = np.divide(np.sin(half), half, out=np.ones_like(half), where=half != 0.0)
    return half, 0.5 * (v_right + v_left) * dt * ratio


def move_along_chord(pose: np.ndarray, half: np.ndarray, chord: np.ndarray) -> np.ndarray:
    """The pose after an arc given by `arc_chord`. pose [N, 3] -> new pose [N, 3]."""
    mid = pose[:, 2] + half
    out = np.empty_like(pose)
    np.add(pose[:, 0], chord * np.cos(mid), out=out[:, 0])
    np.add(pose[:, 1], chord * np.sin(mid), out=out[:, 1])
    out[:, 2] = wrap_angle(mid + half)
    return out
