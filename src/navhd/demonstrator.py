"""A scripted driver that avoids walls and chasers: imitation data and a "trained-like" baseline.

Rules, on the readings in metres (too close = 0, no echo = max range):
- each reading r nearer than `reach` pushes the robot away from its sensor's side with weight
  (reach - r) / reach; `steer` = sum of weight * sin(yaw) (> 0: crowded on the left);
- something ahead nearer than `danger`: turn away from the crowded side, and keep turning that way
  until the front is clear by `clear` (hysteresis: no dithering in a corner);
- otherwise |steer| > `steer_threshold`: veer away; otherwise drive forward (a chaser behind is
  escaped by driving on). It never chooses STOP: standing still lets a chaser catch it.
"""

from __future__ import annotations

import math

import numpy as np

from navhd.actions import FORWARD, FORWARD_LEFT, FORWARD_RIGHT
from navhd.layout import SensorLayout


class ScriptedDemonstrator:
    """Rule-based policy over any sensor layout.

    Args:
        layout: the sensors whose readings `act` gets, in layout order.
        danger: m, turn when anything ahead (|yaw| <= 50 deg) is nearer.
        clear: m, stop that turn once everything ahead is farther.
        reach: m, readings nearer than this push the robot away.
        steer_threshold: veer when |steer| exceeds it (8-sensor units).
    """

    def __init__(
        self,
        layout: SensorLayout,
        danger: float = 0.4,
        clear: float = 0.6,
        reach: float = 1.0,
        steer_threshold: float = 0.2,
    ) -> None:
        arr = layout.as_arrays()
        yaw = np.remainder(arr["yaw"] + math.pi, 2 * math.pi) - math.pi
        self.max_range = arr["max_range"]
        self.front = np.abs(yaw) <= math.radians(50.0)
        self.sin_yaw = np.sin(yaw) * 8.0 / len(layout)  # same steering gain for any sensor count
        if not self.front.any():
            raise ValueError(
                "the demonstrator needs at least one sensor facing forward (+-50 deg)"
            )
        self.danger, self.clear, self.reach = danger, clear, reach
        self.steer_threshold = steer_threshold
        self._turn: int | None = None
        self._turns: np.ndarray | None = None  # act_batch's per-env turns, -1 = none

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Forget the turn in progress: call at the start of an episode.

        Args:
            rows: for `act_batch`, a [E] bool mask of the envs whose episode starts; None: all.
        """
        self._turn = None
        if rows is None:
            self._turns = None
        elif self._turns is not None:
            self._turns[np.asarray(rows, dtype=bool)] = -1

    def _metres(self, x: np.ndarray, normalized: bool | None) -> np.ndarray:
        if normalized is None:
            normalized = x.dtype == np.float32 and bool(np.all((x >= 0.0) & (x <= 1.0)))
        r = x.astype(np.float64) * self.max_range if normalized else x.astype(np.float64)
        # Too close counts as 0 m, no echo as max range, an invalid (NaN) reading as no echo.
        r = np.where(np.isnan(r), self.max_range, r)
        return np.clip(r, 0.0, self.max_range)

    def act_batch(self, readings: np.ndarray, normalized: bool | None = None) -> np.ndarray:
        """`act` for E envs at once, with one turn state per env (row).

        Call `reset(rows=done_mask)` when envs start new episodes (e.g. after a vector env's
        autoreset), so a turn does not carry over into the next episode.

        Shapes: readings [E, d] -> int64 actions [E].
        """
        x = np.asarray(readings)
        if x.ndim != 2 or x.shape[1:] != self.max_range.shape:
            raise ValueError(f"expected [E, {self.max_range.shape[0]}] readings, got {x.shape}")
        r = self._metres(x, normalized)
        if self._turns is None or len(self._turns) != len(r):
            self._turns = np.full(len(r), -1, dtype=np.int64)
        turns = self._turns
        ahead = r[:, self.front].min(axis=1)
        steer = (np.clip((self.reach - r) / self.reach, 0.0, 1.0) * self.sin_yaw).sum(axis=1)
        turns[(turns >= 0) & (ahead > self.clear)] = -1
        start = (turns < 0) & (ahead < self.danger)
        turns[start] = np.where(steer > 0, FORWARD_RIGHT, FORWARD_LEFT)[start]
        veer = np.where(
            steer > self.steer_threshold,
            FORWARD_RIGHT,
            np.where(steer < -self.steer_threshold, FORWARD_LEFT, FORWARD),
        )
        return np.where(turns >= 0, turns, veer).astype(np.int64)

    def act(self, readings: np.ndarray, normalized: bool | None = None) -> int:
        """The action for one frame.

        Args:
            readings: [d] REP 117 ranges in metres, or observations in [0, 1].
            normalized: True for observations, False for metres; None guesses: observations are
                float32 and within [0, 1] (ranges in metres come as float64 or contain an Inf).
        """
        x = np.asarray(readings)
        if x.shape != self.max_range.shape:
            raise ValueError(f"expected {self.max_range.shape[0]} readings, got shape {x.shape}")
        r = self._metres(x, normalized)
        ahead = r[self.front].min()
        steer = float((np.clip((self.reach - r) / self.reach, 0.0, 1.0) * self.sin_yaw).sum())
        if self._turn is not None:
            if ahead > self.clear:
                self._turn = None
            else:
                return self._turn
        if ahead < self.danger:
            self._turn = FORWARD_RIGHT if steer > 0 else FORWARD_LEFT
            return self._turn
        if steer > self.steer_threshold:
            return FORWARD_RIGHT
        if steer < -self.steer_threshold:
            return FORWARD_LEFT
        return FORWARD

    __call__ = act
