"""pymunk rigid-body motion for one world: contacts, tyre friction, chasers pushing the robot.

Why a second motion beside the closed form (world.py): the closed form is what N worlds train
with, as arrays, and it has no contact response (a touch ends the episode, or the robot is held at
its last free substep). The single env, and so the sim_node, defaults to this one for runs that go
on after a touch (terminate_on_collision=False: teleop, demonstrations), where the robot should
slide along what it touched and be shoved by people, as on the floor. Where episodes end at the
touch (every profile) it changes the pose an episode ends at and, through the chasers' contacts
with each other, walls and pillars, how a few episodes end. Both share every other rule;
test_motion_equivalence.py measures where a touch makes them differ and bounds it.

How the wheels drive a rigid body (the pattern of pymunk's top-down "tank" example): a kinematic
control body carries the commanded velocity, and a pivot joint plus a gear joint, both with
max_bias = 0, pull the robot's velocity towards it with at most the force (traction * m * g) and
torque the tyres can hold. Chipmunk integrates positions with the velocity of the previous solve,
so the change of command is also fed forward into the body's velocity (otherwise the robot lags
one step). The command is the chord of the differential-drive arc, so a free robot ends each
step exactly where `geometry.integrate_diff_drive` puts it: the pymunk and the closed-form
(kinematic) backends agree to 1e-6 m until the first contact (tested; ~1e-15 in practice).
Against a wall or a chaser the joints saturate: the robot stops, slides or is shoved.

Chasers are dynamic 60 kg discs driven the same way with at most `chaser_push` newtons, so they
slide along walls, pillars and each other and shove the robot. Units are SI (m, kg, s);
pymunk's default collision slop (0.1) is sized for pixels, so it is set to 0.1 mm.

Stepping: one pymunk step per control step while nothing is within reach of the robot in that
step (exact, see above), `substeps` near obstacles, and `substeps * contact_substeps` near them
when collisions do not end the episode (pushes against walls need the finer step).
"""

from __future__ import annotations

import math

import pymunk

from .world import OneWorld

GRAVITY = 9.81
# The properties' own setters: pymunk routes `body.velocity = v` through a __setattr__ hook first,
# which costs as much as the set itself in this hot loop.
_set_velocity = pymunk.Body.velocity.fset
_set_angular_velocity = pymunk.Body.angular_velocity.fset
ROBOT_TYPE, OBSTACLE_TYPE = 1, 2


class PymunkWorld:
    """Runs the motion of the single env's `OneWorld` in a pymunk space.

    The space, walls, bodies and joints are made once; `build()` after each reset swaps the
    pillars and puts the bodies where the new episode starts.
    """

    def __init__(self, worlds: OneWorld) -> None:
        if not isinstance(worlds, OneWorld):
            raise TypeError(f"PymunkWorld moves a OneWorld, got {type(worlds).__name__}")
        self.worlds = worlds
        cfg = worlds.cfg
        self._touched = False
        space = pymunk.Space()
        space.collision_slop = 1e-4
        space.iterations = 20
        width, height = worlds.arena
        if cfg.walls:
            t = 0.25  # thick walls (no push gets a robot through), inner faces on the edges
            corners = [(0, 0), (width, 0), (width, height), (0, height)]
            for a, b in zip(corners, corners[1:] + corners[:1], strict=True):
                # Offset each wall outwards by its radius so its face is the arena edge.
                nx, ny = (b[1] - a[1]), -(b[0] - a[0])
                norm = math.hypot(nx, ny)
                off = (nx / norm * t, ny / norm * t)
                seg = pymunk.Segment(
                    space.static_body, (a[0] + off[0], a[1] + off[1]),
                    (b[0] + off[0], b[1] + off[1]), t,
                )  # fmt: skip
                seg.friction, seg.collision_type = 0.5, OBSTACLE_TYPE
                space.add(seg)
        size = (cfg.robot_length, cfg.robot_width)
        self.robot = pymunk.Body(cfg.robot_mass, pymunk.moment_for_box(cfg.robot_mass, size))
        shape = pymunk.Poly.create_box(self.robot, size)
        shape.friction, shape.collision_type = 0.5, ROBOT_TYPE
        self.robot_control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        space.add(self.robot, shape, self.robot_control)
        self._moving_shapes = [shape]
        self.space = space
        hold = cfg.traction * cfg.robot_mass * GRAVITY
        self._joint(self.robot_control, self.robot, hold, hold * cfg.wheel_base / 2)
        self.chaser_bodies, self.chaser_controls = [], []
        moment = pymunk.moment_for_circle(cfg.chaser_mass, 0, cfg.chaser_radius)
        for _ in range(cfg.num_chasers):
            body = pymunk.Body(cfg.chaser_mass, moment)
            disc = pymunk.Circle(body, cfg.chaser_radius)
            disc.friction, disc.collision_type = 0.3, OBSTACLE_TYPE
            control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            space.add(body, disc, control)
            self._joint(control, body, cfg.chaser_push, None)
            self._moving_shapes.append(disc)
            self.chaser_bodies.append(body)
            self.chaser_controls.append(control)
        space.on_collision(ROBOT_TYPE, None, begin=self._on_touch)
        self._pillars: list[pymunk.Shape] = []
        self._corner_radius = 0.5 * math.hypot(cfg.robot_length, cfg.robot_width)
        self._fastest_chaser = max(cfg.walk_speed, cfg.chase_speed) if cfg.num_chasers else 0.0

    def build(self) -> None:
        """Put the space in the worlds' (freshly reset) state; call after every reset.

        Chipmunk keeps state that setting positions and velocities does not clear: per-body bias
        velocities (penetration correction, spent at the next step) and cached contacts. Both
        would nudge the first step of the next episode (tested across resets), so a zero-length
        position update spends the biases and re-adding the shapes drops their contacts.
        """
        w = self.worlds
        space = self.space
        if self._pillars:
            space.remove(*self._pillars)
        self._pillars = []
        for x, y, r in w.statics[0].tolist():
            pillar = pymunk.Circle(space.static_body, r, (x, y))
            pillar.friction, pillar.collision_type = 0.5, OBSTACLE_TYPE
            self._pillars.append(pillar)
        if self._pillars:
            space.add(*self._pillars)
        x, y, th = w.pose[0].tolist()
        states = [(self.robot, self.robot_control, (x, y))] + [
            (body, control, (cx, cy))
            for body, control, (cx, cy) in zip(
                self.chaser_bodies, self.chaser_controls, w.chasers[0, :, :2].tolist(),
                strict=True,
            )
        ]  # fmt: skip
        for body, control, xy in states:
            body.position = control.position = xy
            body.velocity = control.velocity = (0.0, 0.0)
            body.angular_velocity = control.angular_velocity = 0.0
            pymunk.Body.update_position(body, 0.0)
        self.robot.angle = self.robot_control.angle = th
        space.remove(*self._moving_shapes)
        space.add(*self._moving_shapes)
        self._robot_cmd, self._omega_cmd = (0.0, 0.0), 0.0
        self._chaser_cmd = [(0.0, 0.0)] * len(self.chaser_bodies)

    def _joint(self, control, body, max_force: float, max_torque: float | None) -> None:
        pivot = pymunk.PivotJoint(control, body, (0, 0), (0, 0))
        pivot.max_bias, pivot.max_force = 0.0, max_force
        gear = pymunk.GearJoint(control, body, 0.0, 1.0)
        gear.max_bias = 0.0
        gear.max_force = math.inf if max_torque is None else max_torque
        self.space.add(pivot, gear)

    def _on_touch(self, arbiter, space, data) -> None:
        self._touched = True

    def move(self, vl: float, vr: float) -> tuple[bool, bool]:
        """One control step with effective wheel speeds (m/s); updates the worlds' state.

        Returns (collided, out_of_bounds) like `OneWorld.move_kinematic_one`.
        """
        w = self.worlds
        cfg = w.cfg
        v = 0.5 * (vl + vr)
        omega = (vr - vl) / cfg.wheel_base
        # Far from everything nothing can touch within the step, and free motion ends where the
        # closed form puts it whatever the step: one pymunk step does. Near things, substeps
        # (finer ones when contacts go on instead of ending the episode).
        reach = (abs(v) + abs(omega) * self._corner_radius + self._fastest_chaser) * w.dt
        if w.gap[0] > reach + 0.02:
            steps = 1
        else:
            steps = cfg.substeps * (1 if cfg.terminate_on_collision else cfg.contact_substeps)
        dts = w.dt / steps
        half = 0.5 * omega * dts
        chord_speed = v * (math.sin(half) / half if abs(half) > 1e-12 else 1.0)
        robot, control = self.robot, self.robot_control
        # Chipmunk moves a body with the velocity its last solve left, i.e. one substep late.
        # Feeding the change of command forward into the body's velocity removes that lag and
        # keeps whatever pushes and contacts added; the joints then hold it there.
        chaser_vel = w.chaser_vel[0].tolist()
        for k, (ctrl, body) in enumerate(
            zip(self.chaser_controls, self.chaser_bodies, strict=True)
        ):
            old = self._chaser_cmd[k]
            new = chaser_vel[k]
            bv = body.velocity
            _set_velocity(body, (bv.x + new[0] - old[0], bv.y + new[1] - old[1]))
            _set_velocity(ctrl, new)
            self._chaser_cmd[k] = new
        collided = False
        self._touched = False
        _set_angular_velocity(robot, robot.angular_velocity + omega - self._omega_cmd)
        _set_angular_velocity(control, omega)
        self._omega_cmd = omega
        start = tuple(w.pose[0].tolist())
        px, py = start[0], start[1]
        arc_per_chord = half / math.sin(half) if half != 0.0 else 1.0
        path = 0.0
        step = self.space.step
        for _ in range(steps):
            mid = robot.angle + half
            new = (chord_speed * math.cos(mid), chord_speed * math.sin(mid))
            old = self._robot_cmd
            rv = robot.velocity
            _set_velocity(robot, (rv.x + new[0] - old[0], rv.y + new[1] - old[1]))
            _set_velocity(control, new)
            self._robot_cmd = new
            step(dts)
            nx, ny = robot.position
            path += arc_per_chord * math.hypot(nx - px, ny - py)
            px, py = nx, ny
            # The end-of-step clearance (Worlds.sense) catches overlaps and leaving the arena;
            # pymunk's contacts catch touches in between.
            collided = collided or self._touched
        w.pose[0] = (px, py, math.remainder(robot.angle, 2 * math.pi))
        for k, body in enumerate(self.chaser_bodies):
            w.chasers[0, k, 0], w.chasers[0, k, 1] = body.position
        w.distance[0] += path
        w.measure_velocity_one(start, path)
        return collided, False
