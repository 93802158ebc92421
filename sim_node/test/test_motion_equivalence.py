"""The single env's two motions, pymunk and the closed form, compared through contact.

Why two: the closed form (world.py) is what the vector env trains with: N worlds as arrays, no
contact dynamics. pymunk (physics.py) is the sim_node's default: rigid bodies, so a robot that
touches something and goes on (terminate_on_collision=False) slides along it and is shoved by
chasers. Every other rule is shared; the motions agree to float precision until a touch. At one:

- Episodes end at the touch (every profile; training): the closed form finishes the step's arc
  into the obstacle, pymunk stops the robot at the touch and pushes the overlap back out (or a
  chaser shoves it). Same step, flags and reward; the final poses differ by less than the step's
  travel (END_* below).
- Episodes go on: the closed form holds the robot at its last free substep, pymunk slides it
  along the surface (SLIDE below). A chaser that reaches a robot the closed form holds still
  passes through it, a state pymunk never reaches: the one-step comparison leaves it out.
- The chasers' own contacts (with each other, walls, pillars): pymunk's discs collide and rub,
  the closed form clamps them into the arena, pushes them out of pillars and lets them pass
  through each other. That moves chasers apart before the robot is touched, and now and then
  changes how an episode ends (counted, bounded below).
"""

import math

import numpy as np
import pytest
from navhd_sim import MicrobotEnv, default_layout, get_profile
from navhd_sim.geometry import clearance
from navhd_sim.physics import PymunkWorld
from navhd_sim.world import OneWorld

FLOAT = 1e-6
"""m: before a touch both integrate the same arcs (~1e-14 m in practice)."""


def step_travel(cfg) -> float:
    """m: the farthest the robot's centre goes in one step (fastest action, stronger motor)."""
    v = max(abs(vl + vr) / 2 for vl, vr in cfg.action_wheels)
    return v * max(cfg.left_gain, cfg.right_gain) * cfg.dt


def chaser_travel(cfg) -> float:
    return max(cfg.walk_speed, cfg.chase_speed) * cfg.dt


def end_tolerance(cfg) -> float:
    """m, pose at the terminating touch (substep s of 2; both are at the same pose after it).

    The closed form then runs the rest of the step (at most one substep: step_travel / 2);
    pymunk pushes the overlap, at most one substep's approach, back out. With chasers, a chaser
    also shoves pymunk's robot, at most chaser_travel. Measured: <= 2.7 cm of 4 cm against walls
    and pillars, <= 5.1 cm of 7 cm with a chaser (200 seeds each).
    """
    return step_travel(cfg) + (chaser_travel(cfg) if cfg.num_chasers else 0.0)


def slide_tolerance(cfg) -> float:
    """m, one step against a wall or pillar that does not end the episode.

    The closed form holds the robot still where pymunk slides it along the surface at up to its
    commanded speed (step_travel), plus pymunk's recovery of its own overlap (slop 0.1 mm,
    squeezes < 2 mm: test_physics.py), 5 mm. Measured: <= 3.96 cm of 4.5 cm (100 seeds).
    """
    return step_travel(cfg) + 0.005


def touched(cfg, worlds) -> str:
    """What the footprint overlaps at the end of an episode: "wall", "pillar" or "chaser"."""
    pose, arena = worlds.pose, worlds.arena
    walls, _ = clearance(pose, cfg.robot_length, cfg.robot_width, arena, True, None)
    pillars, _ = clearance(pose, cfg.robot_length, cfg.robot_width, arena, False,
                           worlds.statics)  # fmt: skip
    return "wall" if walls[0] <= 0 else "pillar" if pillars[0] <= 0 else "chaser"


def run_both(a: MicrobotEnv, b: MicrobotEnv, seed: int) -> tuple[bool, tuple, tuple, float]:
    """One episode of pymunk env `a` and closed-form env `b`, same seed, same random actions.

    Asserts they agree to FLOAT while neither has ended. Returns (chasers agreed up to the last
    step, a's end, b's end, distance between the final poses); an end is (step, terminated,
    truncated, collision, out_of_bounds, reward).
    """
    oa, _ = a.reset(seed=seed)
    ob, _ = b.reset(seed=seed)
    rng = np.random.default_rng(seed)
    chasers_agree = True
    for k in range(a.config.max_steps):
        chasers_agree &= bool(np.all(np.abs(a.chaser_positions - b.chaser_positions) < FLOAT))
        if chasers_agree:
            np.testing.assert_allclose(oa, ob, atol=FLOAT)
        act = int(rng.integers(4))
        oa, ra, ta, tra, ia = a.step(act)
        ob, rb, tb, trb, ib = b.step(act)
        end_a = (k, ta, tra, ia["collision"], ia["out_of_bounds"], ra)
        end_b = (k, tb, trb, ib["collision"], ib["out_of_bounds"], rb)
        if ta or tra or tb or trb:
            return chasers_agree, end_a, end_b, math.dist(ia["pose"][:2], ib["pose"][:2])
        if chasers_agree:
            assert math.dist(ia["pose"][:2], ib["pose"][:2]) < FLOAT
            assert end_a == end_b
    raise AssertionError("the episode did not end within max_steps")


@pytest.mark.parametrize(
    "kind, overrides",
    [
        ("wall", {"num_chasers": 0}),
        ("pillar", {"num_chasers": 0, "num_static": 3}),
        ("chaser", {"start_in_chase": True, "pause_prob": 0.0, "chase_steps": (500, 500)}),
    ],
)
def test_a_touch_that_ends_the_episode_ends_it_alike(kind, overrides):
    a = MicrobotEnv(physics="pymunk", **overrides)
    b = MicrobotEnv(physics="kinematic", **overrides)
    tol = end_tolerance(a.config)
    kinds = []
    for seed in range(60):
        chasers_agree, end_a, end_b, apart = run_both(a, b, seed)
        assert chasers_agree, seed  # one chaser (or none) in an empty arena: nothing to rub
        assert end_a == end_b, (seed, end_a, end_b)  # step, flags, reward
        assert end_b[1] and end_b[3]  # it ended on a collision
        assert apart < tol, (seed, apart, tol)
        kinds.append(touched(b.config, b.worlds))
    assert kinds.count(kind) >= 6, kinds  # the contact named is among those compared


@pytest.mark.parametrize(
    "profile, overrides, least_alike",
    [("nominal", {"num_chasers": 3}, 0.9), ("field", {"num_chasers": 3}, 0.8)],
)
def test_the_chasers_own_contacts_change_few_episode_ends(profile, overrides, least_alike):
    # Measured over these 100 seeds: the chasers moved apart in 21 (nominal) and 61 (field, with
    # 2 pillars) episodes, and 98 and 91 episodes end alike. The bounds leave a few episodes of
    # room; a robot contact that differed would fail the first assert instead.
    a = MicrobotEnv(profile, physics="pymunk", **overrides)
    b = MicrobotEnv(profile, physics="kinematic", **overrides)
    tol = end_tolerance(a.config)
    alike = moved_apart = 0
    for seed in range(100):
        chasers_agree, end_a, end_b, apart = run_both(a, b, seed)
        if chasers_agree:  # only the robot's own touch was left to differ
            assert end_a == end_b, (seed, end_a, end_b)
            assert apart < tol, (seed, apart)
        moved_apart += not chasers_agree
        alike += end_a == end_b
    assert moved_apart >= 15  # the chasers' contacts did happen
    assert alike >= least_alike * 100, alike


def one_step_comparison(cfg, seeds: range, steps: int) -> dict:
    """Both motions through touches that do not end the episode (terminate_on_collision off).

    Free-running from the same seed until the first touch, then each step pymunk starts again
    from the closed form's state (bodies at rest, as after a reset), with the same action and
    random draws, so that one step's difference is measured and not a drift. Steps that start
    with a chaser inside the robot (a closed-form-only state, see above) are left out.

    Returns counts and the [n] pose differences of the steps where either saw a collision.
    """
    layout = default_layout(cfg.robot_length, cfg.robot_width)
    kin, pym = OneWorld(cfg, layout), OneWorld(cfg, layout)
    physics = PymunkWorld(pym)
    firsts, contact, free, flags_differ, rewards_differ = [], [], 0, 0, 0
    for seed in seeds:
        rk, rp = np.random.default_rng(seed), np.random.default_rng(seed)
        kin.reset([0], rk)
        pym.reset([0], rp)
        physics.build()
        actions = np.random.default_rng(seed).choice(4, size=steps, p=(0.1, 0.6, 0.15, 0.15))
        touching = False
        for act in actions.tolist():
            if touching:  # pymunk from the closed form's state
                if kin.gap[0] <= 0.0:
                    out_k = kin.step_one(cfg.action_wheels[act], rk, kin.move_kinematic_one)
                    continue
                for name, value in vars(kin).items():
                    if isinstance(value, np.ndarray) and not name.startswith("_"):
                        getattr(pym, name)[...] = value
                rp.bit_generator.state = rk.bit_generator.state
                physics.build()
            out_k = kin.step_one(cfg.action_wheels[act], rk, kin.move_kinematic_one)
            out_p = pym.step_one(cfg.action_wheels[act], rp, physics.move)
            apart = math.dist(kin.pose[0, :2], pym.pose[0, :2])
            if not (out_k[3] or out_p[3]):
                assert apart < FLOAT
                free += 1
                continue
            if not touching:
                firsts.append((out_k == out_p, apart))
                touching = True
            contact.append(apart)
            flags_differ += out_k[3:] != out_p[3:]
            rewards_differ += out_k[0] != out_p[0]
    return {"firsts": firsts, "contact": np.array(contact), "free": free,
            "flags_differ": flags_differ, "rewards_differ": rewards_differ}  # fmt: skip


def test_a_touch_that_does_not_end_the_episode_walls_and_pillars():
    cfg = get_profile("nominal", num_chasers=0, num_static=3, terminate_on_collision=False,
                      max_steps=10**6)  # fmt: skip
    got = one_step_comparison(cfg, range(30), 200)
    n = len(got["contact"])
    assert n > 3000 and got["free"] > 500  # most steps press against something
    # The first touch, free-running: same step, flags and reward, pose within a slide.
    assert all(same and apart < slide_tolerance(cfg) for same, apart in got["firsts"])
    # pymunk checks touches 4x finer in time here (contact_substeps): a glancing touch between
    # the closed form's substeps is seen by it alone. Measured 1 step in 23,000.
    assert got["flags_differ"] <= 0.001 * n and got["rewards_differ"] <= 0.001 * n
    assert got["contact"].max() < slide_tolerance(cfg)


def test_a_touch_that_does_not_end_the_episode_chasers():
    # pymunk's chasers shove the robot and bump into each other within the step; the closed
    # form's pass through. Measured (100 seeds): flags differ on 0.2 % of contact steps, 99 %
    # of poses within 3.6 cm, the worst 14 cm (two chasers squeezing the robot).
    cfg = get_profile("nominal", num_chasers=2, terminate_on_collision=False, max_steps=10**6)
    got = one_step_comparison(cfg, range(30), 200)
    n = len(got["contact"])
    assert n > 1000
    assert all(same for same, _ in got["firsts"])
    assert got["flags_differ"] <= 0.01 * n and got["rewards_differ"] <= 0.01 * n
    within = np.mean(got["contact"] < end_tolerance(cfg))
    assert within >= 0.99, within
    assert got["contact"].max() < 0.2  # measured 14 cm: no step throws the robot
