"""`MicrobotEnv`: the paper's obstacle-avoidance task (section V-A) as a Gymnasium env."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

# The action set is the robot's (navhd_msgs/msg/Action.msg), re-exported for env users.
from navhd.actions import ACTION_NAMES, FORWARD, FORWARD_LEFT, FORWARD_RIGHT, STOP  # noqa: F401
from navhd.layout import SensorLayout, default_layout

from .profiles import SimConfig, get_profile
from .world import OneWorld


class MicrobotEnv(gym.Env):
    """A SparkFun micro:bot with ultrasound sensors in an arena with chasing obstacles.

    ## Description
    A differential-drive robot (profiles.py: footprint, wheel base, speeds) drives in a walled
    arena (2.67 m square by default, optional pillars) with moving obstacles that random-walk and
    chase it (world.py). Its d ultrasound sensors (layout.py, default the paper's eight MB1010s)
    return the nearest wall or obstacle inside their beams (geometry.py). One step is one sensor
    frame (5 Hz).

    ## Action space
    Discrete(4): 0 STOP (vL = vR = 0), 1 FORWARD (vL = vR > 0), 2 FORWARD_LEFT (vL < vR),
    3 FORWARD_RIGHT (vL > vR); the speeds are `config.action_wheels`. `step_wheels(vl, vr)`
    drives with explicit wheel speeds instead (a cmd_vel).

    ## Observation space
    | index | value                                             | range  |
    |-------|---------------------------------------------------|--------|
    | i < d | normalize(range of sensor i): 1 = no echo, 0 = too close | [0, 1] |
    Box(0, 1, (d,), float32); never NaN.

    ## Reward
    r = alpha - 100 beta: alpha = 1 while the footprint is at least `safe_distance` from every
    wall and obstacle, beta = 1 on a collision or on leaving the arena.

    ## Starting state
    Pillars, robot pose and chasers drawn from `np_random`: the robot `start_clearance` from
    everything, chasers `start_distance` from the robot, chasers walking (or chasing, see config).

    ## Episode end
    Terminated on a collision or on leaving the arena (unless `terminate_on_collision=False`);
    truncated after `max_steps` steps (the env truncates itself; no TimeLimit wrapper needed).

    ## Info
    distance (m this episode), collision, out_of_bounds, min_range (m, the nearest noise-free
    distance any sensor sees, Inf if none), clearance (m, footprint to nearest obstacle),
    ranges_m (float32 [d], REP 117: what a ROS node publishes), pose (x, y, theta), steps.

    ## Arguments
    profile: a name in `profiles.PROFILES` or a SimConfig; layout: SensorLayout (default: the
    eight MB1010s); render_mode: "rgb_array" or "human" (pygame); overrides: SimConfig fields.

    ## Version history
    v0: first version.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 5}

    def __init__(
        self,
        profile: str | SimConfig = "nominal",
        layout: SensorLayout | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        self.config = get_profile(profile, **overrides)
        if self.config.extras.get("randomize"):
            raise ValueError(f"profile {self.config.name!r} draws a world per episode and runs "
                             "only in the vector env (VectorMicrobotEnv)")
        cfg = self.config
        self.layout = layout or default_layout(cfg.robot_length, cfg.robot_width)
        if not isinstance(self.layout, SensorLayout):
            raise TypeError(f"layout must be a SensorLayout, got {type(self.layout).__name__}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.dt = cfg.dt
        self.metadata = {**self.metadata, "render_fps": cfg.control_rate}
        d = len(self.layout)
        self.observation_space = spaces.Box(0.0, 1.0, (d,), np.float32)
        self.action_space = spaces.Discrete(4)
        self.worlds = OneWorld(cfg, self.layout)
        # The motion, chosen once: pymunk's contact dynamics or the closed form (physics.py says
        # why both exist).
        self._physics = None
        self._move = self.worlds.move_kinematic_one
        if cfg.physics == "pymunk":
            from .physics import PymunkWorld

            self._physics = PymunkWorld(self.worlds)
            self._move = self._physics.move
        self._wheel_rows = [tuple(row) for row in self.worlds.action_wheels.tolist()]
        self._started = False
        self._over = False
        self._last_collision = False
        self._last_out = False
        self._window = None

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.worlds.reset([0], self.np_random)
        if self._physics is not None:
            self._physics.build()
        self._started, self._over = True, False
        self._last_collision = self._last_out = False
        if self.render_mode == "human":
            self.render()
        return self.worlds.observation_one(), self._info()

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        if not isinstance(action, int | np.integer) or not 0 <= action <= 3:
            if not (isinstance(action, np.ndarray) and action.shape == () and action.dtype.kind
                    in "iu" and 0 <= action <= 3):  # fmt: skip
                raise ValueError(f"action must be an int in 0..3 {ACTION_NAMES}, got {action!r}")
        return self._advance(self._wheel_rows[int(action)])

    def step_wheels(
        self, v_left: float, v_right: float
    ) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Step with explicit wheel speeds (m/s; clipped to max_wheel_speed) instead of an action.

        For a geometry_msgs/Twist (v, omega): v_left = v - omega * b / 2, v_right = v + omega *
        b / 2 with b = config.wheel_base (see `twist_to_wheels`).
        """
        if not (math.isfinite(v_left) and math.isfinite(v_right)):
            raise ValueError(f"wheel speeds must be finite, got {v_left!r}, {v_right!r}")
        return self._advance((float(v_left), float(v_right)))

    def twist_to_wheels(self, v: float, omega: float) -> tuple[float, float]:
        """Wheel speeds (m/s) of a body velocity (m/s, rad/s)."""
        half = 0.5 * omega * self.config.wheel_base
        return v - half, v + half

    def _advance(self, wheels: tuple[float, float]) -> tuple[np.ndarray, float, bool, bool, dict]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        if self._over:
            raise RuntimeError("the episode is over (terminated or truncated); call reset()")
        w = self.worlds
        step = w.step_one(wheels, self.np_random, self._move)
        reward, terminated, truncated, collision, out = step
        self._last_collision, self._last_out = collision, out
        self._over = terminated or truncated
        if self.render_mode == "human":
            self.render()
        return w.observation_one(), reward, terminated, truncated, self._info()

    def _info(self) -> dict:
        w = self.worlds
        return {
            "distance": float(w.distance[0]),
            "collision": self._last_collision,
            "out_of_bounds": self._last_out,
            "min_range": float(w.true_dist[0].min()),
            "clearance": float(w.gap[0]),
            "ranges_m": w.ranges_m[0].astype(np.float32),
            "pose": (float(w.pose[0, 0]), float(w.pose[0, 1]), float(w.pose[0, 2])),
            "steps": int(w.steps[0]),
        }

    # ------------------------------------------------------------------ state for ROS / tools
    @property
    def pose(self) -> tuple[float, float, float]:
        """(x, y, theta) of the robot, m and rad, in the arena frame (corner at the origin)."""
        x, y, th = self.worlds.pose[0]
        return float(x), float(y), float(th)

    @property
    def velocity(self) -> tuple[float, float]:
        """(v forward m/s, omega rad/s) over the last step, for nav_msgs/Odometry."""
        v, om = self.worlds.body_vel[0]
        return float(v), float(om)

    @property
    def chaser_positions(self) -> np.ndarray:
        """[C, 2] chaser centres, m."""
        return self.worlds.chasers[0, :, :2].copy()

    @property
    def chaser_modes(self) -> np.ndarray:
        """[C] 0 = walking, 1 = chasing."""
        return self.worlds.chaser_mode[0].copy()

    @property
    def obstacles(self) -> np.ndarray:
        """[K, 3] pillars (x, y, r), m."""
        return self.worlds.statics[0].copy()

    @property
    def ranges_m(self) -> np.ndarray:
        """float32 [d] last frame, REP 117 metres (+Inf no echo, -Inf too close)."""
        return self.worlds.ranges_m[0].astype(np.float32)

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() without render_mode; pass render_mode='rgb_array'")
            return None
        from .render import draw_frame

        frame = draw_frame(self)
        if self.render_mode == "rgb_array":
            return frame
        self._show(frame)
        return None

    def _show(self, frame: np.ndarray) -> None:
        import pygame

        if self._window is None:
            pygame.init()
            pygame.display.init()
            self._window = pygame.display.set_mode(frame.shape[1::-1])
            self._clock = pygame.time.Clock()
        surf = pygame.surfarray.make_surface(frame.swapaxes(0, 1))
        self._window.blit(surf, (0, 0))
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.metadata["render_fps"])

    def close(self) -> None:
        if self._window is not None:
            import pygame

            pygame.display.quit()
            pygame.quit()
            self._window = None
