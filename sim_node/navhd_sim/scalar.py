"""geometry.py's formulas for ONE pose in plain floats (what `world.OneWorld` steps with).

Why a second copy: at N = 1 numpy spends ~1 us of call overhead per array operation, and a step
takes ~150 of them; plain floats do the same work several times faster (measured: the single env
runs ~3x faster kinematic and ~2x faster with pymunk than on the batched rules). These
functions mirror geometry.py formula for formula and are tested against it (test_world.py: equal
to 1e-9 on random states, and whole episodes of a one-world vector env and the kinematic single
env agree). The batched versions stay the reference; change both together.
"""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi
PI = math.pi
_WALL_NORMALS = (0.0, 0.5 * math.pi, math.pi, -0.5 * math.pi)
INF = math.inf


def sensor_distances(model, pose: tuple[float, float, float], circles: list) -> list[float]:
    """`geometry.SensorModel.distances` for one pose; circles is a list of (x, y, r).

    Same formulas with the trigonometry of the angle differences expanded
    (cos(off - h) = cos(off) cos(h) + sin(off) sin(h), from dot and cross products), so the
    inner loops need no cos/sin/atan2.
    """
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    sqrt = math.sqrt
    arena = model.arena
    if arena is not None:
        width, height = arena
    out = []
    for sx, sy, cy_, sy_, ch, sh in model.scalar_params:
        ox = x + c * sx - s * sy
        oy = y + s * sx + c * sy
        ca = c * cy_ - s * sy_  # the beam axis, (cos, sin) of theta + yaw
        sa = s * cy_ + c * sy_
        best = INF
        if arena is not None:
            # The four walls unrolled (east, north, west, south): the hot loop of the env.
            aca = ca if ca > 0.0 else -ca
            asa = sa if sa > 0.0 else -sa
            d = width - ox
            d = d if d > 0.0 else 0.0
            if ca >= ch:
                best = d
            else:
                cd = ca * ch + asa * sh
                if cd > 1e-12:
                    best = d / cd
            d = height - oy
            d = d if d > 0.0 else 0.0
            if sa >= ch:
                t = d
            else:
                cd = sa * ch + aca * sh
                t = d / cd if cd > 1e-12 else INF
            if t < best:
                best = t
            d = ox if ox > 0.0 else 0.0
            if -ca >= ch:
                t = d
            else:
                cd = asa * sh - ca * ch
                t = d / cd if cd > 1e-12 else INF
            if t < best:
                best = t
            d = oy if oy > 0.0 else 0.0
            if -sa >= ch:
                t = d
            else:
                cd = aca * sh - sa * ch
                t = d / cd if cd > 1e-12 else INF
            if t < best:
                best = t
        for cx, cy, r in circles:
            dx, dy = cx - ox, cy - oy
            cc2 = dx * dx + dy * dy
            if cc2 <= r * r:
                best = 0.0
                continue
            dot = dx * ca + dy * sa
            if dot <= -r:  # wholly behind the sensor
                continue
            cc = sqrt(cc2)
            if cc - r >= best:  # cannot be nearer than what the beam already sees
                continue
            if dot >= ch * cc:  # the centre is inside the beam
                t = cc - r
            else:
                cross = abs(dx * sa - dy * ca)
                along = dot * ch + cross * sh
                across = cross * ch - dot * sh
                disc = r * r - across * across
                if disc < 0.0 or along <= 0.0:
                    continue
                t = along - sqrt(disc)
            if t < best:
                best = t
        out.append(best)
    return out


def clearance(
    pose: tuple[float, float, float], length: float, width: float,
    arena: tuple[float, float], walls: bool, circles: list,
) -> tuple[float, bool]:  # fmt: skip
    """`geometry.clearance` for one pose: (gap m, out_of_bounds)."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    hx, hy = 0.5 * length, 0.5 * width
    aw, ah = arena
    ac, as_ = abs(c), abs(s)
    centre_x = min(x, aw - x)  # the centre's distance to the nearer wall, < 0 outside
    centre_y = min(y, ah - y)
    edge = min(centre_x - (ac * hx + as_ * hy), centre_y - (as_ * hx + ac * hy))
    if walls:
        gap = edge
        out = centre_x < 0.0 or centre_y < 0.0
    else:
        gap = INF
        out = edge < 0
    for ox, oy, r in circles:
        dx, dy = ox - x, oy - y
        qx = abs(c * dx + s * dy) - hx
        qy = abs(c * dy - s * dx) - hy
        qx = qx if qx > 0.0 else 0.0
        qy = qy if qy > 0.0 else 0.0
        g = math.sqrt(qx * qx + qy * qy) - r
        if g < gap:
            gap = g
    return gap, out


def integrate_diff_drive(
    pose: tuple[float, float, float], vl: float, vr: float, wheel_base: float, dt: float
) -> tuple[float, float, float]:
    """`geometry.integrate_diff_drive` for one pose."""
    v = 0.5 * (vr + vl)
    half = 0.5 * (vr - vl) / wheel_base * dt
    chord = v * dt * (math.sin(half) / half if half != 0.0 else 1.0)
    mid = pose[2] + half
    th = (pose[2] + 2.0 * half + PI) % TWO_PI - PI
    return pose[0] + chord * math.cos(mid), pose[1] + chord * math.sin(mid), th
