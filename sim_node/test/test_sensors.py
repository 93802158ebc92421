"""The ultrasound sensor model: walls, discs, the cone's edges, range limits, many sensors.

The sensor model is closed-form (geometry.py); its stated error is floating point only, which
these tests hold to 1e-9 m, and a dense ray-cast reference (pymunk segment queries) bounds what
a sampled cone would miss.
"""

import math

import numpy as np
import pymunk
import pytest
from navhd_sim import MicrobotEnv
from navhd_sim.geometry import SensorModel

from navhd.layout import SensorLayout, SensorSpec, default_layout, ring_layout

TOL = 1e-9


def one_sensor(yaw=0.0, fov=0.6, x=0.0, y=0.0):
    return SensorLayout((SensorSpec("s", x, y, yaw, fov),))


def read(layout, pose, circles=(), arena=None):
    model = SensorModel(layout, arena)
    c = np.asarray(circles, dtype=np.float64).reshape(1, -1, 3)
    return model.to_rep117(model.distances(np.asarray([pose], dtype=np.float64), c))[0]


@pytest.mark.parametrize("theta", [0.0, 0.5 * math.pi, math.pi, -0.5 * math.pi, 0.2])
def test_sensor_facing_a_wall_reads_its_distance(theta):
    arena = (3.0, 2.0)
    x, y = 1.2, 0.8
    # Distance along the beam axis to the wall it faces, computed independently.
    c, s = math.cos(theta), math.sin(theta)
    along = min(
        (arena[0] - x) / c if c > 1e-9 else math.inf,
        -x / c if c < -1e-9 else math.inf,
        (arena[1] - y) / s if s > 1e-9 else math.inf,
        -y / s if s < -1e-9 else math.inf,
    )
    r = read(one_sensor(fov=1e-6), (x, y, theta), arena=arena)[0]
    assert r == pytest.approx(along, abs=1e-6)  # a needle beam reads the axis distance
    if abs(s) < 1e-9 or abs(c) < 1e-9:  # square on: a wide beam reads the perpendicular too
        assert read(one_sensor(fov=0.6), (x, y, theta), arena=arena)[0] == pytest.approx(
            along, abs=TOL
        )


def test_default_front_sensor_reads_wall_from_its_mount():
    env = MicrobotEnv(num_chasers=0)
    layout = env.layout
    r = read(layout, (1.0, 1.3, 0.0), arena=(2.67, 2.67))
    assert r[0] == pytest.approx(2.67 - 1.0 - env.config.robot_length / 2, abs=TOL)


def test_oblique_wall_reads_the_nearest_point_inside_the_cone():
    # Axis 0.5 rad off the wall's normal, half-angle 0.3: nearest point is on the cone's edge
    # 0.2 rad off the normal, at D / cos(0.2).
    r = read(one_sensor(fov=0.6), (1.0, 1.0, 0.5), arena=(2.0, 10.0))[0]
    assert r == pytest.approx(1.0 / math.cos(0.2), abs=TOL)


def test_pointing_at_nothing_reads_max_range():
    layout = one_sensor()
    r = read(layout, (0.0, 0.0, 0.0), circles=[(7.0, 0.0, 0.2)])  # beyond 6.45 m
    assert r[0] == math.inf
    r = read(layout, (0.0, 0.0, 0.0), circles=[(-2.0, 0.0, 0.2)])  # behind
    assert r[0] == math.inf
    env = MicrobotEnv(num_chasers=0, walls=False, arena_width=3.0, arena_height=3.0)
    obs, info = env.reset(seed=0)
    assert np.all(obs == 1.0) and np.all(np.isposinf(info["ranges_m"]))


def test_too_close_reads_minus_inf():
    r = read(one_sensor(), (0.0, 0.0, 0.0), circles=[(0.15, 0.0, 0.05)])  # 0.10 m < 0.1524
    assert r[0] == -math.inf


def test_the_cone_matters_just_inside_and_just_outside():
    h, d, rad = 0.3, 1.0, 0.05
    edge = h + math.asin(rad / d)  # centre angle at which the disc touches the cone's edge
    layout = one_sensor(fov=2 * h)
    for sign in (1, -1):
        inside = (d * math.cos(edge - 0.01), sign * d * math.sin(edge - 0.01), rad)
        outside = (d * math.cos(edge + 0.01), sign * d * math.sin(edge + 0.01), rad)
        r_in = read(layout, (0, 0, 0), circles=[inside])[0]
        assert math.isfinite(r_in) and d - rad < r_in < d
        assert read(layout, (0, 0, 0), circles=[outside])[0] == math.inf
    # Straight ahead: the near surface of the disc.
    assert read(layout, (0, 0, 0), circles=[(d, 0, rad)])[0] == pytest.approx(d - rad, abs=TOL)


def _raycast_reference(layout, pose, circles, arena, rays=721):
    """Nearest hit over `rays` rays spread across each cone, by pymunk segment queries."""
    space = pymunk.Space()
    w, h = arena
    corners = [(0, 0), (w, 0), (w, h), (0, h)]
    for a, b in zip(corners, corners[1:] + corners[:1], strict=True):
        space.add(pymunk.Segment(space.static_body, a, b, 0.0))
    for x, y, r in circles:
        space.add(pymunk.Circle(space.static_body, r, (x, y)))
    arr = layout.as_arrays()
    model = SensorModel(layout, arena)
    ox, oy, axis = model.origins(np.asarray([pose]))
    out = []
    for i in range(len(layout)):
        best = math.inf
        for a in np.linspace(axis[0, i] - arr["fov"][i] / 2, axis[0, i] + arr["fov"][i] / 2, rays):
            end = (ox[0, i] + 10 * math.cos(a), oy[0, i] + 10 * math.sin(a))
            hit = space.segment_query_first((ox[0, i], oy[0, i]), end, 0.0, pymunk.ShapeFilter())
            if hit is not None:
                best = min(best, 10 * hit.alpha)
        out.append(best)
    return np.array(out)


def test_closed_form_agrees_with_dense_ray_casts():
    rng = np.random.default_rng(0)
    layout = default_layout()
    arena = (2.67, 2.67)
    worst = 0.0
    for _ in range(15):
        pose = (rng.uniform(0.5, 2.1), rng.uniform(0.5, 2.1), rng.uniform(-math.pi, math.pi))
        circles = [(rng.uniform(0.3, 2.4), rng.uniform(0.3, 2.4), rng.uniform(0.05, 0.2))
                   for _ in range(3)]  # fmt: skip
        circles = [c for c in circles if math.hypot(c[0] - pose[0], c[1] - pose[1]) > c[2] + 0.2]
        model = SensorModel(layout, arena)
        exact = model.distances(np.asarray([pose]), np.asarray([circles]).reshape(1, -1, 3))[0]
        rays = _raycast_reference(layout, pose, circles, arena)
        # Rays only sample the cone: never nearer than the exact nearest point, and close to it.
        assert np.all(rays >= exact - 1e-6)
        worst = max(worst, float(np.max(rays - exact)))
    assert worst < 2e-3, f"721 rays per cone miss the nearest point by up to {worst:.4f} m"


def test_108_sensor_layout_works_end_to_end():
    layout = ring_layout(108, fov=2 * math.pi / 108)
    env = MicrobotEnv(layout=layout)
    obs, info = env.reset(seed=1)
    assert obs.shape == (108,) and env.observation_space.contains(obs)
    for _ in range(20):
        obs, _, terminated, truncated, info = env.step(1)
        assert obs.shape == (108,) and info["ranges_m"].shape == (108,)
        if terminated or truncated:
            break
    # In a closed arena every one of the 108 beams sees a wall or the chaser.
    assert np.all(np.isfinite(info["ranges_m"]) | np.isneginf(info["ranges_m"]))
