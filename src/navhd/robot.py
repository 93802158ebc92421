"""The micro:bot's body as the robot side knows it: footprint, wheel base, motion primitives.

Chosen, not measured on a real kit (the simulator's `profiles.py` explains the derivation and
builds its worlds on these values; the policy node turns an action into a cmd_vel with them, and
the bag reader maps a recorded cmd_vel back to the nearest primitive):
- footprint 0.165 m x 0.15 m (length along x, width across the wheels), wheel base 0.13 m;
- primitives as (v_left, v_right) m/s: STOP (0, 0), FORWARD (0.2, 0.2), FORWARD_LEFT (0.06, 0.2),
  FORWARD_RIGHT (0.2, 0.06): forward 0.2 m/s, turns 0.13 m/s at 1.08 rad/s.
"""

from __future__ import annotations

import math

ROBOT_LENGTH = 0.165  # m, footprint along x
ROBOT_WIDTH = 0.15  # m, footprint along y, wheels included
WHEEL_BASE = 0.13  # m, between the wheels' contact lines
MAX_WHEEL_SPEED = 0.45  # m/s, commands are clipped to +-this

# (v_left, v_right) m/s, indexed by navhd.actions: STOP, FORWARD, FORWARD_LEFT, FORWARD_RIGHT.
ACTION_WHEELS: tuple[tuple[float, float], ...] = (
    (0.0, 0.0),
    (0.2, 0.2),
    (0.06, 0.2),
    (0.2, 0.06),
)


def wheels_to_twist(v_left: float, v_right: float, wheel_base: float = WHEEL_BASE
                    ) -> tuple[float, float]:
    """(linear x m/s, angular z rad/s) of a differential drive's wheel speeds."""
    if not (math.isfinite(wheel_base) and wheel_base > 0):
        raise ValueError(f"wheel_base must be a positive number of metres, got {wheel_base!r}")
    return (v_left + v_right) / 2.0, (v_right - v_left) / wheel_base
