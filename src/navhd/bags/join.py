"""Time joins for recorded streams: per-sensor readings into frames, frames to the action in force.

Pure numpy on (time, value) arrays: no bag, no ROS. Times are int64 nanoseconds on ONE clock.

Frames from per-sensor streams (`join_sensors`). Sonars polled through a multiplexer report one
after another; a simulator reports them all at one instant. Both are covered by one rule, the same
one `navhd.range_sync.RangeSync` applies live, so a model sees the same frames in training and on
the robot:
- a *round* closes when every sensor has reported since the last round closed; the frame's time is
  the time of the reading that closed it, and each sensor contributes its latest reading;
- a round also closes, as a failed frame, when a sensor reports a second time before the others
  all have (a dead or lagging sensor must not silently stop the frames, it must be counted);
  that frame's time is that of the reading before the repeat;
- a frame is complete when every sensor has a reading at or before its time that is at most
  `freshness` old: else it is STALE (some reading too old) or INCOMPLETE (a sensor never reported);
- readings still waiting for their round when the streams end make one last INCOMPLETE frame.

Labels (`asof_labels`): the action in force at a frame's time is the latest action at or before
it; older than `freshness`, or none at all, and the frame has no label (-1).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

OK, STALE, INCOMPLETE = 0, 1, 2


@dataclass
class Frames:
    """Frames assembled from per-sensor streams.

    Shapes:
        times [F] int64 ns; ranges [F, d] float64 (NaN where a sensor had no reading);
        status [F] int8, one of OK, STALE, INCOMPLETE.
    """

    times: np.ndarray
    ranges: np.ndarray
    status: np.ndarray


def join_sensors(
    streams: Sequence[tuple[np.ndarray, np.ndarray]], freshness_ns: int
) -> Frames:
    """As-of join of d sensor streams into frames (the rule is in the module docstring).

    Args:
        streams: per sensor, in frame order, (times [n_i] int64 ns, values [n_i] float).
        freshness_ns: the oldest a reading may be at its frame's time.
    """
    d = len(streams)
    if d == 0:
        raise ValueError("join_sensors needs at least one stream")
    times = np.concatenate([np.asarray(t, dtype=np.int64) for t, _ in streams])
    values = np.concatenate([np.asarray(v, dtype=np.float64) for _, v in streams])
    sensor = np.concatenate(
        [np.full(len(t), i, dtype=np.int64) for i, (t, _) in enumerate(streams)])
    order = np.argsort(times, kind="stable")

    latest_t = np.full(d, np.iinfo(np.int64).min, dtype=np.int64)
    latest_v = np.full(d, np.nan)
    seen = np.zeros(d, dtype=bool)
    pending = np.zeros(d, dtype=bool)
    out_t: list[int] = []
    out_v: list[np.ndarray] = []
    out_s: list[int] = []

    def close(at: int) -> None:
        out_t.append(at)
        out_v.append(np.where(seen, latest_v, np.nan))
        if not seen.all():
            out_s.append(INCOMPLETE)
        elif at - int(latest_t.min()) > freshness_ns:
            out_s.append(STALE)
        else:
            out_s.append(OK)
        pending[:] = False

    previous = 0  # time of the last reading: read only once one is pending, so never this 0
    for k in order:
        s, t = sensor[k], int(times[k])
        if pending[s]:
            close(previous)
        latest_t[s], latest_v[s] = t, values[k]
        seen[s] = pending[s] = True
        if pending.all():
            close(t)
        previous = t
    if pending.any():
        out_t.append(previous)
        out_v.append(np.where(seen, latest_v, np.nan))
        out_s.append(INCOMPLETE)
    return Frames(
        np.asarray(out_t, dtype=np.int64),
        np.asarray(out_v, dtype=np.float64).reshape(len(out_t), d),
        np.asarray(out_s, dtype=np.int8),
    )


def asof_labels(
    frame_times: np.ndarray, action_times: np.ndarray, actions: np.ndarray, freshness_ns: int
) -> np.ndarray:
    """The action in force at each frame's time, -1 where none is within `freshness_ns`.

    Shapes:
        frame_times [F]; action_times [A], actions [A] -> labels [F] int64.
    """
    frame_times = np.asarray(frame_times, dtype=np.int64)
    action_times = np.asarray(action_times, dtype=np.int64)
    actions = np.asarray(actions, dtype=np.int64)
    labels = np.full(len(frame_times), -1, dtype=np.int64)
    if len(action_times) == 0 or len(frame_times) == 0:
        return labels
    order = np.argsort(action_times, kind="stable")  # ties: the later-recorded one wins
    action_times, actions = action_times[order], actions[order]
    idx = np.searchsorted(action_times, frame_times, side="right") - 1
    has = idx >= 0
    fresh = np.zeros(len(frame_times), dtype=bool)
    fresh[has] = frame_times[has] - action_times[idx[has]] <= freshness_ns
    labels[fresh] = actions[idx[fresh]]
    return labels


def twist_to_action(
    linear_x: np.ndarray, angular_z: np.ndarray, wheels: np.ndarray, wheel_base: float
) -> np.ndarray:
    """The motion primitive nearest to each velocity command, compared as wheel speeds.

    Args:
        linear_x: m/s; angular_z: rad/s (geometry_msgs/Twist, REP 103).
        wheels: [k, 2] (v_left, v_right) m/s of each primitive, in action order.
        wheel_base: m between the wheels.

    Shapes:
        linear_x [N], angular_z [N] -> [N] int64 in [0, k).
    """
    v = np.asarray(linear_x, dtype=np.float64)
    w = np.asarray(angular_z, dtype=np.float64)
    lr = np.stack([v - w * wheel_base / 2, v + w * wheel_base / 2], axis=-1)
    dist = np.linalg.norm(lr[:, None, :] - np.asarray(wheels, dtype=np.float64)[None], axis=-1)
    return np.argmin(dist, axis=1).astype(np.int64)
