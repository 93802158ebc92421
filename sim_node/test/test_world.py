"""The single env's plain-float world (`OneWorld`, scalar.py) against the batched numpy rules."""

import math

import numpy as np
import pytest
from navhd_sim import get_profile, scalar
from navhd_sim.geometry import SensorModel, clearance, integrate_diff_drive
from navhd_sim.world import OneWorld, Worlds

from navhd.layout import default_layout, ring_layout


@pytest.mark.parametrize("layout", [default_layout(), ring_layout(37, fov=0.4)])
@pytest.mark.parametrize("walls", [True, False])
def test_scalar_sensors_and_clearance_equal_the_batched_ones(layout, walls):
    rng = np.random.default_rng(0)
    arena = (2.67, 2.0)
    model = SensorModel(layout, arena if walls else None)
    for _ in range(200):
        pose = np.array([[rng.uniform(-0.2, 2.9), rng.uniform(-0.2, 2.2), rng.uniform(-4, 4)]])
        circles = np.column_stack([rng.uniform(0, 2.67, 4), rng.uniform(0, 2.0, 4),
                                   rng.uniform(0.05, 0.3, 4)])[None]  # fmt: skip
        want = model.distances(pose, circles)[0]
        got = scalar.sensor_distances(model, tuple(pose[0]), circles[0].tolist())
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
        g, o = clearance(pose, 0.165, 0.15, arena, walls, circles)
        gs, os_ = scalar.clearance(tuple(pose[0]), 0.165, 0.15, arena, walls, circles[0].tolist())
        assert gs == pytest.approx(g[0], abs=1e-12) and os_ == o[0]


def test_scalar_integration_equals_the_batched_one():
    rng = np.random.default_rng(1)
    for _ in range(100):
        pose = rng.uniform(-3, 3, (1, 3))
        vl, vr = rng.uniform(-0.4, 0.4, 2)
        if rng.random() < 0.2:
            vr = vl
        want = integrate_diff_drive(pose, np.array([vl]), np.array([vr]), 0.13, 0.1)[0]
        got = scalar.integrate_diff_drive(tuple(pose[0]), vl, vr, 0.13, 0.1)
        np.testing.assert_allclose(got, want, atol=1e-12)


@pytest.mark.parametrize("profile", ["nominal", "field"])
def test_one_world_steps_equal_the_batched_ones(profile):
    cfg = get_profile(profile, num_chasers=3, walk_steps=(2, 5), chase_steps=(2, 5),
                      pause_prob=0.3)  # fmt: skip
    fast, ref = OneWorld(cfg, default_layout()), Worlds(cfg, default_layout(), 1)
    for w in (fast, ref):
        w.reset([0], np.random.default_rng(5))
    r1, r2 = np.random.default_rng(9), np.random.default_rng(9)
    for _ in range(200):
        out_fast = fast.step_one((0.2, 0.06), r1, fast.move_kinematic_one)
        out_ref = ref.step_kinematic(np.array([[0.2, 0.06]]), r2)
        assert out_fast == tuple(v[0] for v in out_ref)
        np.testing.assert_allclose(fast.observation_one(), ref.observation()[0], atol=1e-6)
        for name in ("chaser_mode", "chaser_timer", "chaser_pause"):
            np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name))
        np.testing.assert_allclose(fast.circles, ref.circles, atol=1e-9)
        np.testing.assert_allclose(fast.pose, ref.pose, atol=1e-9)
        np.testing.assert_allclose(fast.ranges_m, ref.ranges_m, atol=1e-9)
        np.testing.assert_allclose(fast.body_vel, ref.body_vel, atol=1e-9)
        if out_ref[1][0]:
            for w, r in ((fast, r1), (ref, r2)):
                w.reset([0], r)
    assert math.isfinite(float(fast.distance[0]))


@pytest.mark.parametrize("n", [1, 8])
@pytest.mark.parametrize(
    "overrides",
    [{}, {"terminate_on_collision": False}, {"walls": False, "num_static": 2, "num_chasers": 3}],
)
def test_the_step_leaves_the_clearance_of_the_final_pose(n, overrides):
    # step_kinematic reuses the last substep's clearance instead of computing it again.
    cfg = get_profile("field", **overrides)
    w = Worlds(cfg, default_layout(), n)
    rng = np.random.default_rng(3)
    w.reset(np.arange(n), rng)
    wheels = w.action_wheels[rng.integers(0, 4, (300, n))]
    for k in range(300):
        _, terminated, *_ = w.step_kinematic(wheels[k], rng)
        gap, oob = clearance(w.pose, cfg.robot_length, cfg.robot_width, w.arena, cfg.walls,
                             w.circles)  # fmt: skip
        np.testing.assert_allclose(w.gap, gap, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(w.oob, oob)
        if terminated.any():
            w.reset(np.flatnonzero(terminated), rng)
