"""Decide whether a sensor frame is fit to act on, and say once why not (ROS-free).

The policy node runs every frame through a `FrameGuard`: a frame of the wrong length or layout is
malformed; each reading is judged by `judge_readings` (REP 117: +Inf: nothing within range, far;
-Inf: too close; NaN, and finite values outside [min_range, max_range], make that sensor
unknown). An unknown sensor holds its last valid reading for a short while; when more than
`max_unknown` sensors are unknown the frame is unusable. Whatever is wrong, the policy commands
STOP: a micro:bot that stands still cannot hit anything that is not chasing it.

Training data goes through the same rules: `navhd.bags.read_imitation` runs the recorded frames
through a `FrameGuard`, so a model learns from exactly the inputs, and only the frames, that the
policy would act on.

`TroubleLog` turns a stream of verdicts into log lines: one when trouble starts or changes kind,
one when it clears, nothing in between (a 50 Hz sensor fault must not write 50 lines a second).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from navhd.layout import SensorLayout, normalize

MAX_UNKNOWN = 2  # policy_node's `max_unknown` default
HOLD_FRAMES = 5
RANGE_TOLERANCE = 0.01  # m


class Reading(enum.IntEnum):
    """What one range reading is, by REP 117 and the sensor's limits (`judge_readings`)."""

    VALID = 0  # finite, within [min_range, max_range]
    NO_ECHO = 1  # +Inf: nothing within max_range (far)
    TOO_CLOSE = 2  # -Inf: nearer than min_range
    NAN = 3  # NaN: the driver says the reading is invalid
    OUT_OF_RANGE = 4  # finite but outside [min_range, max_range]: not a valid reading

    @property
    def unknown(self) -> bool:
        return self >= Reading.NAN


def judge_readings(
    ranges_m: np.ndarray,
    min_range: np.ndarray,
    max_range: np.ndarray,
    tolerance: float = RANGE_TOLERANCE,
) -> np.ndarray:
    """The `Reading` of every range: the one rule for what the policy (and training) can use.

    Args:
        ranges_m: metres, REP 117, in layout order.
        min_range, max_range: the layout's limits per sensor, m.
        tolerance: m of slack on [min_range, max_range] for rounding in foreign drivers.

    Shapes:
        ranges_m [..., d], min_range [d], max_range [d] -> int8 [..., d] of `Reading` values;
        `>= Reading.NAN` is unknown.
    """
    r = np.asarray(ranges_m, dtype=np.float64)
    kinds = np.full(r.shape, Reading.VALID, dtype=np.int8)
    finite = np.isfinite(r)
    kinds[r == np.inf] = Reading.NO_ECHO
    kinds[r == -np.inf] = Reading.TOO_CLOSE
    kinds[np.isnan(r)] = Reading.NAN
    outside = finite & ((r < min_range - tolerance) | (r > max_range + tolerance))
    kinds[outside] = Reading.OUT_OF_RANGE
    return kinds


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
    """The guard's answer for one frame: `obs` in [0, 1] when usable, else None and the reason.

    `readings` is `judge_readings` of the frame (None when it was malformed).
    """

    obs: np.ndarray | None
    reason: Reason
    detail: str = ""
    unknown: int = 0
    readings: np.ndarray | None = None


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
        max_unknown: int = MAX_UNKNOWN,
        hold_frames: int = HOLD_FRAMES,
        tolerance: float = RANGE_TOLERANCE,
    ) -> None:
        self.layout = layout
        self.max_unknown = max_unknown
        self.hold_frames = hold_frames
        self.tolerance = tolerance
        arrays = layout.as_arrays()
        self._min_range = arrays["min_range"]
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
        obs, readings = self.check_frames(ranges[None])
        unknown = readings[0] >= Reading.NAN
        n_unknown = int(unknown.sum())
        if n_unknown > self.max_unknown:
            names = [self.layout.frame_ids[i] for i in np.flatnonzero(unknown)]
            return Verdict(
                None,
                Reason.UNKNOWN,
                f"{n_unknown} unknown sensors (max {self.max_unknown}): {names}",
                n_unknown,
                readings[0],
            )
        return Verdict(obs[0], Reason.GREEDY, "", n_unknown, readings[0])

    def check_frames(self, frames_m) -> tuple[np.ndarray, np.ndarray]:
        """`check` for frames of the layout's width, in the order they came: the same answers
        (and the same state after) as one `check` each, at numpy speed (for recorded runs).

        Shapes:
            frames_m [N, d] m -> obs float32 [N, d] (a refused frame's row is NaN),
            readings int8 [N, d] (`judge_readings`).
        """
        d = len(self.layout)
        ranges = np.asarray(frames_m, dtype=np.float64).reshape(-1, d)
        readings = judge_readings(ranges, self._min_range, self._max_range, self.tolerance)
        unknown = readings >= Reading.NAN
        usable = unknown.sum(axis=1) <= self.max_unknown
        obs = np.full(ranges.shape, np.nan, dtype=np.float32)
        u = unknown[usable]
        if len(u) == 0:
            return obs, readings  # a refused frame changes nothing
        o = normalize(np.where(u, 0.0, ranges[usable]), self._max_range)
        # An unknown sensor holds the value of the last usable frame in which it was known, for
        # `hold_frames` frames; after that it reads 0.0 (too close). A run of unknowns from the
        # first frame continues the run (and the value) left by the frames checked before.
        rows = np.arange(len(u))[:, None]
        last_known = np.maximum.accumulate(np.where(u, -1, rows), axis=0)
        age = np.where(last_known >= 0, rows - last_known, rows + 1 + self._age)
        held = np.where(last_known >= 0, o[np.maximum(last_known, 0), np.arange(d)], self._last)
        o = np.where(u & (age <= self.hold_frames), held, o).astype(np.float32)
        obs[usable] = o
        self._age, self._last = age[-1], o[-1].copy()
        return obs, readings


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
