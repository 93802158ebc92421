"""Assemble one frame from per-sensor range messages (robots that publish a topic per sonar).

The micro:bot's sonars are polled one after another through a multiplexer, so their stamps differ
by up to a polling period. A frame is complete when every sensor has a reading within `window`
seconds of the newest one, and it is emitted once: the next frame needs a reading newer than the
frame's oldest from every sensor.

Stamps are hostile input: a reading stamped far in the future would become "the frame already
emitted" and silence every genuine one after it. Given the receiver's clock (`now`), a reading
stamped more than `tolerance` seconds away from it is never stored, only counted (`bad_stamps`).
"""

from __future__ import annotations

import numpy as np


class RangeSync:
    """Latest-reading-per-sensor synchronizer.

    Args:
        frame_ids: the sensors, in frame (layout) order.
        window: s; how far apart the readings of one frame may be.
    """

    def __init__(self, frame_ids: tuple[str, ...] | list[str], window: float,
                 tolerance: float = float("inf")) -> None:
        self.index = {fid: i for i, fid in enumerate(frame_ids)}
        self.window = window
        self.tolerance = tolerance
        self.bad_stamps = 0
        self._ranges = np.full(len(frame_ids), np.nan)
        self._stamps = np.full(len(frame_ids), -np.inf)
        self._emitted_after = -np.inf
        self.unknown_frames = 0

    def add(self, frame_id: str, stamp: float, range_m: float,
            now: float | None = None) -> tuple[float, np.ndarray] | None:
        """Record one reading; returns (stamp of the newest reading, ranges [d]) when complete.

        `now`: the receiver's clock, s; a reading stamped outside now +- tolerance is dropped.
        """
        i = self.index.get(frame_id)
        if i is None:
            self.unknown_frames += 1
            return None
        if not np.isfinite(stamp) or (now is not None and abs(stamp - now) > self.tolerance):
            self.bad_stamps += 1
            return None
        self._ranges[i] = range_m
        self._stamps[i] = stamp
        newest = self._stamps.max()
        if self._stamps.min() <= self._emitted_after or newest - self._stamps.min() > self.window:
            return None
        self._emitted_after = newest
        return float(newest), self._ranges.copy()
