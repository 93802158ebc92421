"""Decide whether a sensor frame is fit to act on, and say once why not (ROS-free).

The policy node runs every frame through a `FrameGuard`: a frame of the wrong length or layout is
malformed; REP 117 values are mapped as the simulator trained them (+Inf: nothing within range,
far; -Inf: too close); NaN, and finite values outside [min_range, max_range], make that sensor
unknown. An unknown sensor holds its last valid reading for a short while; when more than
`max_unknown` sensors are unknown the frame is unusable. Whatever is wrong, the policy commands
STOP: a micro:bot that stands still cannot hit anything that is not chasing it.

`TroubleLog` turns a stream of verdicts into log lines: one when trouble starts or changes kind,
one when it clears, nothing in between (a 50 Hz sensor fault must not write 50 lines a second).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from navhd.layout import SensorLayout, normalize


class Reason(enum.Enum):
    """Why an action was chosen; names match navhd_msgs/Action REASON_* constants."""

    GREEDY = enum.auto()
    EXPLORE = enum.auto()
    STALE = enum.auto()
    MALFORMED = enum.auto()
    UNKNOWN = enum.auto()
    COMMANDED = enum.auto()

    @property
    def is_failsafe(self) -> bool:
        return self in (Reason.STALE, Reason.MALFORMED, Reason.UNKNOWN)


@dataclass(frozen=True)
class Verdict:
    """The guard's answer for one frame: `obs` in [0, 1] when usable, else None and the reason."""

    obs: np.ndarray | None
    reason: Reason
    detail: str = ""
    unknown: int = 0


class FrameGuard:
    """Validates frames of ranges in metres for one sensor layout.

    Args:
        layout: the layout the model was trained on (order, min/max range per sensor).
        max_unknown: how many unknown (NaN or out-of-range) sensors a frame may have and still be
            used, each holding its last valid value; more means STOP.
        hold_frames: how many consecutive frames an unknown sensor may hold its last value; after
            that it counts as too close (0.0), the cautious guess.
        tolerance: m of slack on [min_range, max_range] for rounding in foreign drivers.
    """

    def __init__(
        self,
        layout: SensorLayout,
        max_unknown: int = 2,
        hold_frames: int = 5,
        tolerance: float = 0.01,
    ) -> None:
        self.layout = layout
        self.max_unknown = max_unknown
        self.hold_frames = hold_frames
        arrays = layout.as_arrays()
        self._low = arrays["min_range"] - tolerance
        self._high = arrays["max_range"] + tolerance
        self._max_range = arrays["max_range"]
        self._last = np.zeros(len(layout), dtype=np.float32)
        self._age = np.full(len(layout), hold_frames + 1)

    def check(self, ranges_m, layout_version: int | None = None) -> Verdict:
        d = len(self.layout)
        try:
            ranges = np.asarray(ranges_m, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            return Verdict(None, Reason.MALFORMED, f"ranges are not numbers: {exc}")
        if ranges.shape[0] != d:
            return Verdict(None, Reason.MALFORMED, f"{ranges.shape[0]} ranges, expected {d}")
        if layout_version is not None and layout_version != self.layout.version:
            return Verdict(
                None,
                Reason.MALFORMED,
                f"layout version {layout_version}, expected {self.layout.version}",
            )
        finite = np.isfinite(ranges)
        out_of_range = finite & ((ranges < self._low) | (ranges > self._high))
        unknown = np.isnan(ranges) | out_of_range
        n_unknown = int(unknown.sum())
        if n_unknown > self.max_unknown:
            names = [self.layout.frame_ids[i] for i in np.flatnonzero(unknown)]
            return Verdict(
                None,
                Reason.UNKNOWN,
                f"{n_unknown} unknown sensors (max {self.max_unknown}): {names}",
                n_unknown,
            )
        obs = normalize(np.where(unknown, 0.0, ranges), self._max_range)
        self._age = np.where(unknown, self._age + 1, 0)
        hold = unknown & (self._age <= self.hold_frames)
        obs[hold] = self._last[hold]  # the rest of the unknown stay at 0.0: too close
        self._last = obs.copy()
        return Verdict(obs, Reason.GREEDY, "", n_unknown)


class TroubleLog:
    """One log line per episode of trouble: when it starts, changes kind, or clears."""

    def __init__(self) -> None:
        self._current: Reason | None = None
        self.episodes = 0

    def report(self, reason: Reason, detail: str = "") -> str | None:
        trouble = reason if reason.is_failsafe else None
        if trouble == self._current:
            return None
        previous, self._current = self._current, trouble
        if trouble is None:
            assert previous is not None, "unchanged state returned above"
            return f"input usable again after {previous.name.lower()}: resuming the policy"
        self.episodes += 1
        return f"fail-safe STOP ({trouble.name.lower()}): {detail}"


class StaleWatch:
    """Tracks the time of the last frame; stale once `timeout` seconds pass without one."""

    def __init__(self, timeout: float) -> None:
        self.timeout = timeout
        self._last: float | None = None

    def frame(self, now: float) -> None:
        self._last = now

    def stale(self, now: float) -> bool:
        return self._last is None or now - self._last > self.timeout

    def age(self, now: float) -> float:
        return float("inf") if self._last is None else now - self._last
