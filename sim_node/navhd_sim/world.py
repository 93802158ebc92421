"""The simulated world as batched numpy state: N independent arenas stepped at once.

Two classes, one set of rules:
- `Worlds` steps N arenas as arrays, with the closed-form (kinematic) motion; the vector env
  holds one. Its methods have no per-mode branches.
- `OneWorld` is a `Worlds` of one arena for the single env: it keeps the arrays (the env's
  properties and the renderer read them) and runs the per-step rules in plain floats (the `*_one`
  methods, with scalar.py's formulas). At n = 1 numpy's per-call overhead is most of the cost:
  the batched rules run the single env about 3x slower (kinematic) and 2x slower (pymunk) than
  the float ones, so the copy pays for itself. `OneWorld.step_one` takes the motion as an
  argument: its own closed form, or pymunk's (physics.py), chosen once by the env.
Resets, chaser behaviour, sensing, noise, reward and termination are the same in both, with the
same random draws in the same order, so a single kinematic env and a one-world vector env with
the same seed run the same episode (tested, as are the float rules against the batched ones).

Chasers (the person of the paper's experiment) are a small state machine per chaser:
walk (random heading drift at walk_speed, turning back from walls) for walk_steps, then chase
(head for the robot, or where it will be after lead_time, at chase_speed, pausing now and then for
pause_steps) for chase_steps, then walk again.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from navhd.layout import SensorLayout

from . import scalar
from .geometry import (
    SensorModel,
    apply_sonar_noise,
    arc_chord,
    clearance,
    move_along_chord,
    wrap_angle,
)
from .profiles import SimConfig

WALK, CHASE = 0, 1
_MAX_TRIES = 500


class Worlds:
    """State and rules of `n` arenas. Arrays are public (read them, do not resize them).

    Attributes (shapes):
        pose [n, 3] (x, y, theta), m and rad, world frame with a corner of the arena at 0.
        body_vel [n, 2] (v forward m/s, omega rad/s) of the last step.
        circles [n, K + C, 3] (x, y, r): K pillars then C chasers; `chasers` is its view [n, C, 3].
        chaser_xy [n, C, 2] is the chasers' (x, y), a view too.
        chaser_vel [n, C, 2], chaser_heading [n, C], chaser_mode [n, C] (WALK / CHASE),
        chaser_timer [n, C] steps left in the phase, chaser_pause [n, C] steps left of a pause.
        distance [n] m travelled this episode, steps [n], ranges_m [n, d] (REP 117),
        true_dist [n, d] noise-free distances (Inf: nothing in the cone),
        gap [n] and oob [n]: `geometry.clearance` at the current pose.
    """

    def __init__(self, cfg: SimConfig, layout: SensorLayout, n: int) -> None:
        if n < 1:
            raise ValueError(f"need at least one world, got {n}")
        self.cfg, self.layout, self.n = cfg, layout, n
        self.dt = cfg.dt
        self.arena = (cfg.arena_width, cfg.arena_height)
        self.sensors = SensorModel(layout, self.arena if cfg.walls else None)
        self.max_range = self.sensors.max_range
        self.action_wheels = np.asarray(cfg.action_wheels, dtype=np.float64)
        self.gains = np.array([cfg.left_gain, cfg.right_gain])
        k, c, d = cfg.num_static, cfg.num_chasers, len(layout)
        self.pose = np.zeros((n, 3))
        self.body_vel = np.zeros((n, 2))
        self.circles = np.zeros((n, k + c, 3))
        self.circles[:, k:, 2] = cfg.chaser_radius
        self.chasers = self.circles[:, k:]
        self.statics = self.circles[:, :k]
        self.chaser_xy = self.chasers[..., :2]
        self.chaser_vel = np.zeros((n, c, 2))
        self.chaser_heading = np.zeros((n, c))
        self.chaser_mode = np.zeros((n, c), dtype=np.int64)
        self.chaser_timer = np.zeros((n, c), dtype=np.int64)
        self.chaser_pause = np.zeros((n, c), dtype=np.int64)
        self.pending = np.zeros((n, cfg.control_latency, 2))
        self.distance = np.zeros(n)
        self.steps = np.zeros(n, dtype=np.int64)
        self.ranges_m = np.zeros((n, d))
        self.true_dist = np.zeros((n, d))
        self.gap = np.zeros(n)
        self.oob = np.zeros(n, dtype=bool)
        r = cfg.chaser_radius
        self._chaser_lo = r  # the box that keeps chasers inside the arena, per axis
        self._chaser_hi = np.array([cfg.arena_width - r, cfg.arena_height - r])
        m = r + 0.1  # chasers walking nearer than this to a wall turn back from it
        self._walk_lo, self._walk_hi = m, np.array([cfg.arena_width - m, cfg.arena_height - m])

    # ------------------------------------------------------------------ reset
    def reset(self, indices: np.ndarray | list[int], rng: np.random.Generator) -> None:
        """New episodes in worlds `indices`: pillars, robot, chasers, then a sensor frame."""
        idx = np.asarray(indices, dtype=np.int64)
        for i in idx:
            self._place(int(i), rng)
        self.body_vel[idx] = 0.0
        self.chaser_vel[idx] = 0.0
        self.pending[idx] = 0.0
        self.distance[idx] = 0.0
        self.steps[idx] = 0
        self.sense(idx, rng)

    def _place(self, i: int, rng: np.random.Generator) -> None:
        """Rejection-sample pillars, robot and chasers of world i (plain floats: it runs alone)."""
        cfg = self.cfg
        w, h = self.arena
        lo, hi = cfg.static_radius
        gap = cfg.static_gap
        pillars: list[tuple[float, float, float]] = []
        for _ in range(cfg.num_static):
            for _ in range(_MAX_TRIES):
                r = rng.uniform(lo, hi)
                x, y = rng.uniform(r + gap, w - r - gap), rng.uniform(r + gap, h - r - gap)
                if all(math.hypot(px - x, py - y) >= pr + r + gap for px, py, pr in pillars):
                    pillars.append((x, y, r))
                    break
            else:
                raise RuntimeError(f"could not place {cfg.num_static} pillars in {w} x {h} m")
        if pillars:
            self.statics[i] = pillars
        margin = 0.5 * math.hypot(cfg.robot_length, cfg.robot_width)
        for _ in range(_MAX_TRIES):
            pose = (rng.uniform(margin, w - margin), rng.uniform(margin, h - margin),
                    rng.uniform(-math.pi, math.pi))  # fmt: skip
            g, _ = scalar.clearance(
                pose, cfg.robot_length, cfg.robot_width, self.arena, True, pillars
            )
            if g >= cfg.start_clearance:
                self.pose[i] = pose
                break
        else:
            raise RuntimeError("could not place the robot clear of walls and pillars")
        rc = cfg.chaser_radius
        others = list(pillars)
        for j in range(cfg.num_chasers):
            for _ in range(_MAX_TRIES):
                x, y = rng.uniform(rc, w - rc), rng.uniform(rc, h - rc)
                free = all(math.hypot(ox - x, oy - y) >= orr + rc for ox, oy, orr in others)
                far = math.hypot(x - pose[0], y - pose[1]) >= cfg.start_distance
                if free and far:
                    self.chasers[i, j, :2] = (x, y)
                    others.append((x, y, rc))
                    break
            else:
                raise RuntimeError(
                    f"could not place {cfg.num_chasers} chasers {cfg.start_distance} m from the "
                    "robot; enlarge the arena or lower start_distance"
                )
            self.chaser_heading[i, j] = rng.uniform(-math.pi, math.pi)
            mode = CHASE if cfg.start_in_chase else WALK
            lo_s, hi_s = cfg.chase_steps if mode == CHASE else cfg.walk_steps
            self.chaser_mode[i, j] = mode
            self.chaser_timer[i, j] = rng.integers(lo_s, hi_s + 1)
            self.chaser_pause[i, j] = 0

    def hold_chaser_phase(self, idx: np.ndarray | list[int], mode: int, steps: int) -> None:
        """Keep the chasers of worlds `idx` in `mode` (WALK / CHASE) for the next `steps` steps.

        For sessions whose phases are scripted (the paper's user play: walk, then chase): the
        phase timer is set past `steps`, so the state machine does not switch on its own; pauses
        still start at random while chasing. Entering a phase clears a pause, as a switch does.
        """
        if mode not in (WALK, CHASE):
            raise ValueError(f"mode must be WALK ({WALK}) or CHASE ({CHASE}), got {mode!r}")
        if not isinstance(steps, int | np.integer) or steps < 0:
            raise ValueError(f"steps must be an int >= 0, got {steps!r}")
        rows = np.asarray(idx, dtype=np.int64)
        entering = self.chaser_mode[rows] != mode
        self.chaser_pause[rows] = np.where(entering, 0, self.chaser_pause[rows])
        self.chaser_mode[rows] = mode
        self.chaser_timer[rows] = int(steps) + 1  # update_chasers counts down before it checks

    # ------------------------------------------------------------------ one control step
    def wheel_command(self, wheels: np.ndarray) -> np.ndarray:
        """Commanded (v_left, v_right) [n, 2] -> what the motors do: latency, asymmetry, limits."""
        if self.cfg.control_latency:
            out = self.pending[:, 0].copy()
            self.pending[:, :-1] = self.pending[:, 1:]
            self.pending[:, -1] = wheels
        else:
            out = wheels
        lim = self.cfg.max_wheel_speed
        return np.minimum(np.maximum(out * self.gains, -lim), lim)  # np.clip, minus its wrapper

    def update_chasers(self, rng: np.random.Generator) -> None:
        """Advance each chaser's walk / chase / pause machine one step; sets chaser_vel."""
        cfg = self.cfg
        c = cfg.num_chasers
        if c == 0:
            return
        n = self.n
        z = rng.standard_normal((n, c))
        u = rng.random((3, n, c))
        mode, timer, pause = self.chaser_mode, self.chaser_timer, self.chaser_pause
        timer -= 1
        switch = timer <= 0
        if switch.any():
            mode[switch] = 1 - mode[switch]
            lo = np.where(mode == CHASE, cfg.chase_steps[0], cfg.walk_steps[0])
            span = np.where(mode == CHASE, cfg.chase_steps[1], cfg.walk_steps[1]) - lo + 1
            timer[switch] = (lo + np.floor(u[0] * span).astype(np.int64))[switch]
            pause[switch] = 0
        np.maximum(pause - 1, 0, out=pause)
        chasing = mode == CHASE
        start = chasing & (pause == 0) & (u[1] < cfg.pause_prob)
        if start.any():  # rare: most steps skip the masked write
            plo, phi = cfg.pause_steps
            pause[start] = (plo + np.floor(u[2] * (phi - plo + 1)).astype(np.int64))[start]

        xy = self.chaser_xy
        head = self.chaser_heading + cfg.heading_noise * z
        # Walking into a wall: mirror the heading back into the arena. Per axis at once:
        # [n, C, 2] positions against the (cos, sin) of the heading.
        direction = np.empty((n, c, 2))
        np.cos(head, out=direction[..., 0])
        np.sin(head, out=direction[..., 1])
        flip = ((xy < self._walk_lo) & (direction < 0)) | ((xy > self._walk_hi) & (direction > 0))
        if flip.any():
            head = np.where(flip[..., 0], math.pi - head, head)
            head = np.where(flip[..., 1], -head, head)
        target = self.pose[:, None, :2]
        if cfg.lead_time:
            th = self.pose[:, 2:3]
            lead = cfg.lead_time * self.body_vel[:, 0:1]
            target = target + np.stack((lead * np.cos(th), lead * np.sin(th)), axis=-1)
        to_target = target - xy
        head = np.where(chasing, np.arctan2(to_target[..., 1], to_target[..., 0]), head)
        self.chaser_heading[:] = head
        speed = np.where(chasing, cfg.chase_speed, cfg.walk_speed)
        if pause.any():
            speed[chasing & (pause > 0)] = 0.0  # a chaser pausing stands still
        vel = self.chaser_vel
        np.multiply(speed, np.cos(head), out=vel[..., 0])
        np.multiply(speed, np.sin(head), out=vel[..., 1])

    def move_kinematic(self, wheels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closed-form motion of robots and chasers over one control step, in cfg.substeps.

        Collisions are checked after every substep. With terminate_on_collision off, a substep
        that would overlap is not taken (the robot stops at the obstacle instead of passing it).
        Leaves gap and oob at the final pose (`sense(..., clearance_known=True)` reuses them).

        Returns (collided [n], out_of_bounds [n]).
        """
        cfg = self.cfg
        dts = self.dt / cfg.substeps
        vl, vr = wheels[:, 0], wheels[:, 1]
        # Every substep runs at the same wheel speeds: the same arc, and the same chaser shift.
        half, chord = arc_chord(vl, vr, cfg.wheel_base, dts)
        shift = self.chaser_vel * dts if cfg.num_chasers else None
        # A substep taken moves the robot along an arc of length |v| dts (distance is the path).
        arc = np.abs(0.5 * (vr + vl)) * dts
        path = np.zeros(self.n) if not cfg.terminate_on_collision else cfg.substeps * arc
        start = self.pose.copy()
        for k in range(cfg.substeps):
            new = move_along_chord(self.pose, half, chord)
            if shift is not None:
                self.chaser_xy += shift
                self.confine_chasers()
            gap, oob = clearance(
                new, cfg.robot_length, cfg.robot_width, self.arena, cfg.walls, self.circles
            )
            hit = gap <= 0.0
            if k == 0:
                collided, out = hit, oob
            else:
                collided, out = collided | hit, out | oob
            if cfg.terminate_on_collision:
                self.pose[:] = new
                continue
            stay = hit | oob
            self.pose[:] = np.where(stay[:, None], self.pose, new)
            path += np.where(stay, 0.0, arc)
            if k == cfg.substeps - 1 and stay.any():
                # The gap at the pose kept, after the chasers' last shift.
                gap, oob = clearance(
                    self.pose, cfg.robot_length, cfg.robot_width, self.arena, cfg.walls,
                    self.circles,
                )  # fmt: skip
        self.gap[:], self.oob[:] = gap, oob
        self.distance += path
        self._measure_velocity(start, path)
        return collided, out

    def _measure_velocity(self, start: np.ndarray, path: np.ndarray) -> None:
        """body_vel from the step's motion: signed path length / dt and heading change / dt."""
        dt = self.dt
        d = self.pose - start
        forward = d[:, 0] * np.cos(start[:, 2]) + d[:, 1] * np.sin(start[:, 2])
        np.divide(np.where(forward < 0.0, -path, path), dt, out=self.body_vel[:, 0])
        np.divide(wrap_angle(d[:, 2]), dt, out=self.body_vel[:, 1])

    def confine_chasers(self) -> None:
        """Keep chasers in the arena and out of the pillars (kinematic stand-in for contacts)."""
        cfg = self.cfg
        xy = self.chaser_xy
        # np.clip to the arena, per axis, without its Python wrapper.
        np.maximum(xy, self._chaser_lo, out=xy)
        np.minimum(xy, self._chaser_hi, out=xy)
        if cfg.num_static:
            d = xy[:, :, None, :] - self.statics[:, None, :, :2]
            dist = np.sqrt((d * d).sum(-1))
            need = self.statics[:, None, :, 2] + cfg.chaser_radius
            push = np.where(dist < need, need / np.maximum(dist, 1e-9) - 1.0, 0.0)
            xy += (d * push[..., None]).sum(axis=2)

    def sense(
        self, idx: np.ndarray | slice, rng: np.random.Generator, clearance_known: bool = False
    ) -> None:
        """A sensor frame for worlds `idx`: true_dist, then ranges_m (noisy in `field`).

        Also gap and oob, unless `clearance_known` (move_kinematic left them at this pose).
        """
        dist = self.sensors.distances(self.pose[idx], self.circles[idx])
        self.true_dist[idx] = dist
        if self.cfg.has_noise:
            dist = apply_sonar_noise(dist, self.cfg, self.sensors.min_range, rng)
        self.ranges_m[idx] = self.sensors.to_rep117(dist)
        if not clearance_known:
            cfg = self.cfg
            self.gap[idx], self.oob[idx] = clearance(
                self.pose[idx], cfg.robot_length, cfg.robot_width, self.arena, cfg.walls,
                self.circles[idx],
            )  # fmt: skip

    def outcome(self, collided: np.ndarray, out: np.ndarray) -> tuple[np.ndarray, ...]:
        """Reward r = alpha - 100 beta and the episode's end, for the step just taken.

        Args:
            collided, out: [n] what the motion reported (touches in between substeps).

        Returns (reward, terminated, truncated, collision, out_of_bounds), each [n].
        """
        cfg = self.cfg
        collision = collided | (self.gap <= 0.0)
        out_of_bounds = out | self.oob
        beta = collision | out_of_bounds
        alpha = (self.gap >= cfg.safe_distance) & ~beta
        reward = cfg.alive_reward * alpha - cfg.collision_penalty * beta
        terminated = beta if cfg.terminate_on_collision else np.zeros(self.n, dtype=bool)
        truncated = (self.steps >= cfg.max_steps) & ~terminated
        return reward, terminated, truncated, collision, out_of_bounds

    def observation(self, idx: np.ndarray | slice = slice(None)) -> np.ndarray:
        """normalize() of ranges_m, float32 [n, d] (inlined: the sim never emits NaN)."""
        scaled = self.ranges_m[idx] / self.max_range
        return np.minimum(np.maximum(scaled, 0.0), 1.0).astype(np.float32)

    def step_kinematic(
        self, wheels: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, ...]:
        """One control step of all n worlds with commanded wheel speeds [n, 2].

        Returns `outcome()`'s (reward, terminated, truncated, collision, out_of_bounds).
        """
        effective = self.wheel_command(wheels)
        self.update_chasers(rng)
        collided, out = self.move_kinematic(effective)
        self.steps += 1
        self.sense(slice(None), rng, clearance_known=True)
        return self.outcome(collided, out)


class OneWorld(Worlds):
    """The single env's world: `Worlds` with n = 1, stepped in plain floats.

    The batched methods still work on it (n = 1); `sense` and `update_chasers` are replaced by
    float versions (the same rules and random draws), and the `*_one` methods are the rest of a
    step in plain Python values. The module docstring says why.
    """

    def __init__(self, cfg: SimConfig, layout: SensorLayout) -> None:
        super().__init__(cfg, layout, 1)
        self._obs_one: np.ndarray | None = None
        self._limits = list(
            zip(self.sensors.min_range.tolist(), self.sensors.max_range.tolist(), strict=True)
        )

    def step_one(
        self,
        wheels: tuple[float, float],
        rng: np.random.Generator,
        move: Callable[[float, float], tuple[bool, bool]],
    ) -> tuple[float, bool, bool, bool, bool]:
        """One control step with commanded (v_left, v_right), m/s.

        Args:
            move: the motion, effective wheel speeds -> (collided, out_of_bounds):
                `self.move_kinematic_one` or a `physics.PymunkWorld`'s `move`.

        Returns `outcome_one()`'s (reward, terminated, truncated, collision, out_of_bounds).
        """
        vl, vr = self.wheel_command_one(*wheels)
        self.update_chasers(rng)
        collided, out = move(vl, vr)
        self.steps += 1
        self.sense(0, rng)
        return self.outcome_one(collided, out)

    def step_kinematic(
        self, wheels: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, ...]:
        """`Worlds.step_kinematic` for the one world: `step_one` with the closed-form motion,
        its results as [1] arrays (a one-env VectorMicrobotEnv steps this way)."""
        vl, vr = wheels[0].tolist()
        reward, terminated, truncated, collision, out = self.step_one(
            (vl, vr), rng, self.move_kinematic_one)
        return (np.array([reward]), np.array([terminated]), np.array([truncated]),
                np.array([collision]), np.array([out]))

    def wheel_command_one(self, v_left: float, v_right: float) -> tuple[float, float]:
        """`wheel_command` in plain floats."""
        cfg = self.cfg
        if cfg.control_latency:
            vl, vr = self.pending[0, 0].tolist()
            self.pending[0, :-1] = self.pending[0, 1:]
            self.pending[0, -1] = (v_left, v_right)
        else:
            vl, vr = v_left, v_right
        lim = cfg.max_wheel_speed
        vl = min(max(vl * cfg.left_gain, -lim), lim)
        vr = min(max(vr * cfg.right_gain, -lim), lim)
        return vl, vr

    def update_chasers(self, rng: np.random.Generator) -> None:
        """`Worlds.update_chasers` in plain floats (same draws, same rules)."""
        cfg = self.cfg
        nc = cfg.num_chasers
        if nc == 0:
            return
        z = rng.standard_normal((1, nc))[0].tolist()
        u = rng.random((3, 1, nc))[:, 0].tolist()
        mode, timer, pause = self.chaser_mode[0], self.chaser_timer[0], self.chaser_pause[0]
        modes, timers, pauses = mode.tolist(), timer.tolist(), pause.tolist()
        heads = self.chaser_heading[0].tolist()
        xy = self.chasers[0, :, :2].tolist()
        aw, ah = self.arena
        m = cfg.chaser_radius + 0.1
        x, y, th = self.pose[0].tolist()
        lead = cfg.lead_time * float(self.body_vel[0, 0])
        tx, ty = x + lead * math.cos(th), y + lead * math.sin(th)
        plo, phi = cfg.pause_steps
        vel = self.chaser_vel[0]
        for j in range(nc):
            timers[j] -= 1
            if timers[j] <= 0:
                modes[j] = 1 - modes[j]
                lo, hi = cfg.chase_steps if modes[j] == CHASE else cfg.walk_steps
                timers[j] = lo + math.floor(u[0][j] * (hi - lo + 1))
                pauses[j] = 0
            pauses[j] = max(pauses[j] - 1, 0)
            chasing = modes[j] == CHASE
            if chasing and pauses[j] == 0 and u[1][j] < cfg.pause_prob:
                pauses[j] = plo + math.floor(u[2][j] * (phi - plo + 1))
            cx, cy = xy[j]
            if chasing:
                head = math.atan2(ty - cy, tx - cx)
                speed = 0.0 if pauses[j] > 0 else cfg.chase_speed
            else:
                head = heads[j] + cfg.heading_noise * z[j]
                ch, sh = math.cos(head), math.sin(head)
                if (cx < m and ch < 0) or (cx > aw - m and ch > 0):
                    head = math.pi - head
                if (cy < m and sh < 0) or (cy > ah - m and sh > 0):
                    head = -head
                speed = cfg.walk_speed
            heads[j] = head
            vel[j, 0] = speed * math.cos(head)
            vel[j, 1] = speed * math.sin(head)
        mode[:] = modes
        timer[:] = timers
        pause[:] = pauses
        self.chaser_heading[0] = heads

    def move_kinematic_one(self, vl: float, vr: float) -> tuple[bool, bool]:
        """`move_kinematic` in plain floats."""
        cfg = self.cfg
        dts = self.dt / cfg.substeps
        pose = tuple(self.pose[0].tolist())
        start = pose
        k = cfg.num_static
        circles = self.circles[0].tolist()
        vel = self.chaser_vel[0].tolist()
        statics = circles[:k]
        rc = cfg.chaser_radius
        aw, ah = self.arena
        collided = out = False
        dist = 0.0
        arc = abs(0.5 * (vr + vl)) * dts  # the path of a substep taken, as move_kinematic
        for sub in range(cfg.substeps):
            new = scalar.integrate_diff_drive(pose, vl, vr, cfg.wheel_base, dts)
            for j, (vx, vy) in enumerate(vel):
                c = circles[k + j]
                cx = min(max(c[0] + vx * dts, rc), aw - rc)
                cy = min(max(c[1] + vy * dts, rc), ah - rc)
                px = py = 0.0
                for sx, sy, sr in statics:
                    dx, dy = cx - sx, cy - sy
                    d = math.sqrt(dx * dx + dy * dy)
                    need = sr + rc
                    if d < need:
                        push = need / max(d, 1e-9) - 1.0
                        px += dx * push
                        py += dy * push
                c[0], c[1] = cx + px, cy + py
            gap, oob = scalar.clearance(
                new, cfg.robot_length, cfg.robot_width, self.arena, cfg.walls, circles
            )
            hit = gap <= 0.0
            moved = pose if (not cfg.terminate_on_collision and (hit or oob)) else new
            if moved is pose and sub == cfg.substeps - 1:  # the gap at the pose kept
                gap, oob = scalar.clearance(
                    pose, cfg.robot_length, cfg.robot_width, self.arena, cfg.walls, circles
                )
            if moved is new:
                dist += arc
            pose = moved
            collided = collided or hit
            out = out or oob
        self.pose[0] = pose
        if circles:
            self.circles[0] = circles
        self.gap[0], self.oob[0] = gap, oob
        self.distance[0] += dist
        self.measure_velocity_one(start, dist)
        return collided, out

    def measure_velocity_one(self, start: tuple[float, float, float], path: float) -> None:
        """`_measure_velocity` in plain floats (the pymunk motion uses it too)."""
        dt = self.dt
        x, y, th = self.pose[0].tolist()
        forward = (x - start[0]) * math.cos(start[2]) + (y - start[1]) * math.sin(start[2])
        self.body_vel[0, 0] = (-path if forward < 0.0 else path) / dt
        self.body_vel[0, 1] = ((th - start[2] + math.pi) % (2 * math.pi) - math.pi) / dt

    def sense(
        self, idx: np.ndarray | slice | int, rng: np.random.Generator,
        clearance_known: bool = False,
    ) -> None:  # fmt: skip
        """`Worlds.sense` of the one world (whatever `idx`) in plain floats."""
        cfg = self.cfg
        pose = tuple(self.pose[0].tolist())
        circles = self.circles[0].tolist()
        dist = scalar.sensor_distances(self.sensors, pose, circles)
        self.true_dist[0] = dist
        if cfg.has_noise:
            noisy = apply_sonar_noise(self.true_dist, cfg, self.sensors.min_range, rng)
            self.ranges_m[:] = self.sensors.to_rep117(noisy)
            self._obs_one = None
        else:
            # REP 117 ranges and their normalize() in one pass of plain floats.
            ranges, obs = [], []
            for d, (lo, hi) in zip(dist, self._limits, strict=True):
                if d > hi:
                    ranges.append(math.inf)
                    obs.append(1.0)
                elif d < lo:
                    ranges.append(-math.inf)
                    obs.append(0.0)
                else:
                    ranges.append(d)
                    obs.append(d / hi)
            self.ranges_m[0] = ranges
            self._obs_one = np.array(obs, dtype=np.float32)
        if not clearance_known:
            self.gap[0], self.oob[0] = scalar.clearance(
                pose, cfg.robot_length, cfg.robot_width, self.arena, cfg.walls, circles
            )

    def observe_layout(
        self, sensors: SensorModel, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """What another sensor layout reads in the current state: float32 [d] observation.

        Several layouts can so be read from one trajectory (datasets that differ only in the
        sensor count). Draws nothing from the world's generator, so the episode does not depend
        on which layouts are read; a noisy profile's noise comes from `rng`, required then.

        Args:
            sensors: `SensorModel(layout, arena)` of the layout, built once by the caller.
            rng: the noise's generator (noisy profiles only).
        """
        if self.cfg.has_noise and rng is None:
            raise ValueError(f"profile {self.cfg.name!r} is noisy: pass the noise's rng")
        pose = tuple(self.pose[0].tolist())
        dist = np.array([scalar.sensor_distances(sensors, pose, self.circles[0].tolist())])
        if self.cfg.has_noise:
            assert rng is not None
            dist = apply_sonar_noise(dist, self.cfg, sensors.min_range, rng)
        scaled = sensors.to_rep117(dist)[0] / sensors.max_range
        return np.minimum(np.maximum(scaled, 0.0), 1.0).astype(np.float32)

    def observation_one(self) -> np.ndarray:
        """float32 [d] observation, from the last sensor frame."""
        if self._obs_one is not None:
            return self._obs_one
        return self.observation()[0]

    def outcome_one(self, collided: bool, out: bool) -> tuple[float, bool, bool, bool, bool]:
        """`outcome` in plain Python values."""
        cfg = self.cfg
        gap = float(self.gap[0])
        collision = collided or gap <= 0.0
        out_of_bounds = out or bool(self.oob[0])
        beta = collision or out_of_bounds
        alpha = gap >= cfg.safe_distance and not beta
        reward = float(cfg.alive_reward * alpha - cfg.collision_penalty * beta)
        terminated = beta and cfg.terminate_on_collision
        truncated = int(self.steps[0]) >= cfg.max_steps and not terminated
        return reward, terminated, truncated, collision, out_of_bounds
