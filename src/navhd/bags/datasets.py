"""Training sets from rosbag2 recordings: (observation, action) pairs and DQN transitions.

Ranges come from a `navhd_msgs/RangeArray` topic (our sim, our robot) or from per-sensor
`sensor_msgs/Range` topics `<ns>/range/<sensor>` (robots recorded elsewhere); labels from a
`navhd_msgs/Action` topic or a `geometry_msgs/Twist` / `TwistStamped` cmd_vel topic (mapped to the
nearest motion primitive of a sim profile's wheel speeds). Topics are found by type when not named:
a RangeArray topic is preferred to per-sensor Range topics (it is synchronized at the source) and
an Action topic to cmd_vel (it carries the discrete choice itself); two candidates of the same kind
are ambiguous and raise, naming them.

One clock per join (`clock`): "header" uses the messages' header stamps (exact when the Action
copies the stamp of the RangeArray it answers, as policy_node and demonstrator_node do); "receive"
uses the recorder's receive times; "auto" takes header stamps when every joined stream has them
(non-zero) and they overlap in time, else receive times. Twist has no header, so a cmd_vel label
means receive times.

Readings are judged and mapped by the policy's own `navhd.failsafe.FrameGuard`, run over the
frames in the order the policy would have seen them: +Inf is far (1.0), -Inf too close (0.0); NaN
and finite values outside [min_range, max_range] (10 m, 1e30, FLT_MAX, a negative range) are
unknown, hold the sensor's last valid value for a few frames, then read as too close; a frame with
more than `max_unknown` unknown sensors is one the policy refuses, so it is not trained on.

Every frame that does not become a training pair is counted in the stats under one reason:
dropped_stale / dropped_incomplete (per-sensor join, see `navhd.bags.join`), dropped_invalid
(wrong length, unknown layout version, undecodable bytes: what the policy calls malformed;
`invalid_reasons` says which), dropped_unknown (the FrameGuard refused it: too many unknown
sensors; `unknown_readings` counts the unknown readings by kind, in kept frames too),
dropped_unlabeled (no action in force), dropped_failsafe (the action in force was a policy node's
fail-safe STOP: Action.reason STALE, MALFORMED or UNKNOWN).

A message definition in the bag that lacks a field these readers use (or gives it another type)
is a BagError naming the bag, the topic and the field: such bytes cannot be decoded.
"""
from __future__ import annotations

import math
import warnings
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from navhd import robot
from navhd.bags.join import INCOMPLETE, OK, STALE, asof_labels, join_sensors, twist_to_action
from navhd.bags.storage import (
    Bag,
    BagError,
    BagWarning,
    Msg,
    check_definition,
    expand_paths,
    iter_decoded,
    open_bag,
)

if TYPE_CHECKING:
    from navhd.layout import SensorLayout, SensorSpec
    from navhd.learn.data import TransitionArrays

RANGE_ARRAY = "navhd_msgs/msg/RangeArray"
RANGE = "sensor_msgs/msg/Range"
LAYOUT = "navhd_msgs/msg/SensorLayout"
ACTION = "navhd_msgs/msg/Action"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
TRANSITION = "navhd_msgs/msg/Transition"
NUM_ACTIONS = 4  # navhd_msgs/Action.NUM_ACTIONS

_IMITATION_TYPES = {RANGE_ARRAY, RANGE, LAYOUT, ACTION, TWIST, TWIST_STAMPED}
_COUNTS = ("frames", "dropped_stale", "dropped_incomplete", "dropped_unknown", "dropped_invalid",
           "dropped_unlabeled", "dropped_failsafe")
# Action.reason values of the policy node's fail-safe STOPs (navhd.failsafe.Reason): what the robot
# did because its input was unusable is not a demonstration of driving.
FAILSAFE_REASONS = (2, 3, 4)  # REASON_STALE, REASON_MALFORMED, REASON_UNKNOWN
_FAILSAFE_LABEL = -2


def read_imitation(
    paths: str | Path | Iterable[str | Path],
    *,
    range_topic: str | list[str] | None = None,
    action_topic: str | None = None,
    layout: SensorLayout | str | Path | None = None,
    freshness: float = 0.5,
    clock: str = "auto",
    wheels: np.ndarray | None = None,
    wheel_base: float | None = None,
    on_damage: str = "warn",
    max_unknown: int | None = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """(observation, action) pairs from one or more recordings.

    Args:
        paths: bag folders and/or bare .mcap/.db3 files; each is joined on its own.
        range_topic: a RangeArray topic, a namespace holding `<ns>/<sensor>` Range topics
            (e.g. '/microbot/range'), or a list of Range topics; found by type when None.
            A Range topic's sensor is the last part of its name (`range/<frame_id>`, as
            navhd_msgs/SensorInfo names it), matched against the layout's frame ids.
        action_topic: an Action, Twist or TwistStamped topic; found by type when None.
        layout: a `navhd.layout.SensorLayout` (or a YAML path) that fixes the sensor order
            and the max ranges; else the bag's SensorLayout message, else (per-sensor bags) the
            Range messages' own limits, in topic-name order.
        freshness: s; the oldest a reading (and the action in force) may be at a frame's time.
        clock: "auto", "header" or "receive" (module docstring).
        wheels, wheel_base: [4, 2] (v_left, v_right) m/s and m of the primitives a cmd_vel is
            mapped to (nearest); default the micro:bot's (`navhd.robot`).
        on_damage: "warn" (use what is readable, warn with BagWarning) or "raise" (BagError).
        max_unknown: the policy node's `max_unknown` (`navhd.failsafe.FrameGuard`); default its
            default.

    Returns:
        obs float32 [N, d] in [0, 1] (what `FrameGuard.check` gives the policy), actions int64
        [N], and stats: the counts above summed over the bags, `invalid_reasons` (messages
        refused, by reason), `unknown_readings` (by kind), `damage`, `unchecked` (files whose
        records carry no checksum), `layout` (the SensorLayout used), `sensor_order`, `clock`,
        `range_source`,
        `distro`, `action_topic`, `range_topics` (one value, or a list when the bags differ),
        and `per_bag` (the same for each bag).

    Raises:
        BagError: no usable data, ambiguous or missing topics, bags of different widths, a
            message definition without a field read here, or damage with on_damage="raise".
    """
    from navhd.failsafe import MAX_UNKNOWN

    if clock not in ("auto", "header", "receive"):
        raise ValueError(f"clock must be 'auto', 'header' or 'receive', got {clock!r}")
    if not (isinstance(freshness, int | float) and math.isfinite(freshness) and freshness > 0):
        raise ValueError(f"freshness must be a positive number of seconds, got {freshness!r}")
    fixed_layout = _as_layout(layout)
    obs_parts: list[np.ndarray] = []
    act_parts: list[np.ndarray] = []
    per_bag: list[dict[str, Any]] = []
    for path in expand_paths(paths):
        bag = open_bag(path, _IMITATION_TYPES)
        _report_damage(bag, on_damage)
        obs, actions, stats = _imitation_from_bag(
            bag, range_topic, action_topic, fixed_layout, int(freshness * 1e9), clock,
            _primitives(wheels, wheel_base), MAX_UNKNOWN if max_unknown is None else max_unknown)
        if obs_parts and obs.shape[1] != obs_parts[0].shape[1]:
            raise BagError(f"{path}: frames of {obs.shape[1]} sensors, the bags before had "
                           f"{obs_parts[0].shape[1]}")
        obs_parts.append(obs)
        act_parts.append(actions)
        per_bag.append(stats)
    total: dict[str, Any] = {k: sum(s[k] for s in per_bag) for k in _COUNTS}
    if total["frames"] == 0:
        raise BagError("no training pairs in " + ", ".join(str(s["path"]) for s in per_bag)
                       + ": " + ", ".join(f"{k}={v}" for k, v in total.items()))
    used_layout: SensorLayout = per_bag[0]["layout"]
    total.update(per_bag=per_bag, layout=used_layout, sensor_order=list(used_layout.frame_ids),
                 bags=len(per_bag), damage=[d for s in per_bag for d in s["damage"]],
                 unchecked=[u for s in per_bag for u in s["unchecked"]],
                 other_distro_decodes=sum(s["other_distro_decodes"] for s in per_bag),
                 invalid_reasons=dict(sum((Counter(s["invalid_reasons"]) for s in per_bag),
                                          Counter())),
                 unknown_readings=dict(sum((Counter(s["unknown_readings"]) for s in per_bag),
                                           Counter())))
    for key in ("clock", "range_source", "distro", "action_topic", "range_topics"):
        values = [s[key] for s in per_bag]
        total[key] = values[0] if all(v == values[0] for v in values) else values
    return np.concatenate(obs_parts), np.concatenate(act_parts), total


def _report_damage(bag: Bag, on_damage: str) -> None:
    if on_damage not in ("warn", "raise"):
        raise ValueError(f"on_damage must be 'warn' or 'raise', got {on_damage!r}")
    if not bag.damage:
        return
    text = f"{bag.path}: " + "; ".join(bag.damage)
    if on_damage == "raise":
        raise BagError(text)
    warnings.warn(text + " (on_damage='raise' refuses such bags)", BagWarning, stacklevel=3)


def _as_layout(layout: SensorLayout | str | Path | None) -> SensorLayout | None:
    if layout is None:
        return None
    from navhd.layout import SensorLayout, load_layout

    if isinstance(layout, SensorLayout):
        return layout
    if isinstance(layout, str | Path):
        return load_layout(layout)
    raise TypeError(f"layout must be a SensorLayout or a YAML path, got {type(layout).__name__}")


def _primitives(wheels: np.ndarray | None,
                wheel_base: float | None) -> tuple[np.ndarray, float]:
    w = np.asarray(robot.ACTION_WHEELS if wheels is None else wheels, dtype=np.float64)
    return w.reshape(-1, 2), float(robot.WHEEL_BASE if wheel_base is None else wheel_base)


# ---------------------------------------------------------------- topics


def _of_type(bag: Bag, *types: str) -> list[str]:
    return sorted(t for t, ty in bag.all_topics.items() if ty in types)


def _choose_ranges(bag: Bag, range_topic: str | list[str] | tuple[str, ...] | None,
                   ) -> tuple[str, list[str]]:
    """('array', [topic]) or ('sensors', [Range topics])."""
    if isinstance(range_topic, list | tuple):
        missing = [t for t in range_topic if bag.all_topics.get(t) != RANGE]
        if missing:
            raise BagError(f"{bag.path}: not sensor_msgs/Range topics in this bag: {missing}")
        return "sensors", list(range_topic)
    if range_topic is not None:
        kind = bag.all_topics.get(range_topic)
        if kind == RANGE_ARRAY:
            return "array", [range_topic]
        if kind == RANGE:
            return "sensors", [range_topic]
        prefix = range_topic.rstrip("/") + "/"
        under = [t for t in _of_type(bag, RANGE) if t.startswith(prefix) and "/" not in
                 t[len(prefix):]]
        if under:
            return "sensors", under
        raise BagError(f"{bag.path}: {range_topic!r} is neither a RangeArray/Range topic nor a "
                       f"namespace of Range topics; range topics here: "
                       f"{_of_type(bag, RANGE_ARRAY, RANGE)}")
    arrays = _of_type(bag, RANGE_ARRAY)
    if len(arrays) == 1:
        return "array", arrays
    if len(arrays) > 1:
        raise BagError(f"{bag.path}: several RangeArray topics {arrays}; pass range_topic=")
    groups: dict[str, list[str]] = {}
    for t in _of_type(bag, RANGE):
        groups.setdefault(t.rsplit("/", 1)[0], []).append(t)
    if len(groups) == 1:
        return "sensors", next(iter(groups.values()))
    if len(groups) > 1:
        raise BagError(f"{bag.path}: Range topics under several namespaces {sorted(groups)}; "
                       "pass range_topic=")
    raise BagError(f"{bag.path}: no RangeArray or sensor_msgs/Range topic; topics: "
                   f"{bag.all_topics}")


def _choose_actions(bag: Bag, action_topic: str | None) -> str:
    if action_topic is not None:
        if bag.all_topics.get(action_topic) not in (ACTION, TWIST, TWIST_STAMPED):
            raise BagError(f"{bag.path}: {action_topic!r} is not an Action/Twist topic here "
                           f"(it is {bag.all_topics.get(action_topic)})")
        return action_topic
    for types in ((ACTION,), (TWIST, TWIST_STAMPED)):
        found = _of_type(bag, *types)
        if len(found) == 1:
            return found[0]
        if len(found) > 1:
            raise BagError(f"{bag.path}: several {'/'.join(types)} topics {found}; "
                           "pass action_topic=")
    raise BagError(f"{bag.path}: no Action or cmd_vel (Twist) topic; topics: {bag.all_topics}")


def _stamp_ns(msg: Msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


# ---------------------------------------------------------------- imitation, one bag


def _imitation_from_bag(
    bag: Bag, range_topic: str | list[str] | None, action_topic: str | None,
    fixed_layout: SensorLayout | None, freshness_ns: int, clock: str,
    primitives: tuple[np.ndarray, float], max_unknown: int,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    kind, range_topics = _choose_ranges(bag, range_topic)
    act_topic = _choose_actions(bag, action_topic)
    for topic in (*range_topics, act_topic, *_of_type(bag, LAYOUT)):
        check_definition(bag, topic)
    invalid: Counter[str] = Counter()
    act_t, actions, act_stamped = _action_stream(bag, act_topic, primitives, invalid)
    if kind == "array":
        frame_t, status, ranges, row_layouts, layout, stamped = _array_frames(
            bag, range_topics[0], fixed_layout, invalid)
    else:
        layout, streams, stamped = _sensor_streams(bag, range_topics, fixed_layout, invalid)
    range_header_times = (frame_t["header"] if kind == "array" else
                          np.concatenate([t for t, _v in streams["header"]]))
    use_header = _pick_clock(clock, stamped, act_stamped, range_header_times, act_t["header"],
                             freshness_ns)
    which = "header" if use_header else "receive"
    if kind == "array":
        ft = frame_t[which]
    else:
        frames = join_sensors(streams[which], freshness_ns)
        ft, status, ranges = frames.times, frames.status, frames.ranges
        row_layouts = [layout] * len(ft)

    counts = dict.fromkeys(_COUNTS, 0)
    counts["dropped_stale"] = int((status == STALE).sum())
    counts["dropped_incomplete"] = int((status == INCOMPLETE).sum())
    counts["dropped_invalid"] = int((status == _INVALID).sum())
    ok = status == OK
    guarded, refused, unknown_readings = _guard_frames(ranges, row_layouts, ok, max_unknown)
    counts["dropped_unknown"] = int(refused.sum())
    ok &= ~refused
    labels = asof_labels(ft, act_t[which], actions, freshness_ns)
    failsafe = ok & (labels == _FAILSAFE_LABEL)
    counts["dropped_failsafe"] = int(failsafe.sum())
    ok &= ~failsafe
    unlabeled = ok & (labels < 0)
    counts["dropped_unlabeled"] = int(unlabeled.sum())
    ok &= ~unlabeled
    counts["frames"] = int(ok.sum())

    stats = dict(counts, path=str(bag.path), range_topics=range_topics, action_topic=act_topic,
                 range_source=kind, clock=which, distro=bag.distro, damage=list(bag.damage),
                 unchecked=list(bag.unchecked), invalid_reasons=dict(invalid),
                 unknown_readings=unknown_readings,
                 other_distro_decodes=bag.other_distro_decodes, layout=layout)
    return guarded[ok], labels[ok], stats


_INVALID = 3  # a frame status beside join.OK / STALE / INCOMPLETE


def _guard_frames(
    ranges: np.ndarray, row_layouts: list[SensorLayout | None], ok: np.ndarray, max_unknown: int,
) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """The policy's view of each frame: `FrameGuard.check_frames` over the usable frames, in
    order, with a fresh guard wherever the layout changes (as policy_node makes one).

    Returns the model inputs [F, d] float32 (NaN where refused or not checked), the frames the
    guard refused [F] bool, and the unknown readings of the checked frames by kind.
    """
    from navhd.failsafe import FrameGuard, Reading

    obs = np.full(ranges.shape, np.nan, np.float32)
    kinds = np.zeros(len(Reading), np.int64)
    rows = np.flatnonzero(ok)
    layouts = [row_layouts[i] for i in rows]
    starts = [k for k in range(len(rows)) if k == 0 or layouts[k] != layouts[k - 1]]
    for a, b in zip(starts, [*starts[1:], len(rows)], strict=True):
        layout = layouts[a]
        assert layout is not None, "frames of an unknown layout are _INVALID"
        part = rows[a:b]
        obs[part], readings = FrameGuard(layout, max_unknown=max_unknown).check_frames(
            ranges[part])
        kinds += np.bincount(readings.reshape(-1), minlength=len(Reading))
    refused = ok & np.isnan(obs).any(axis=1)
    names = {Reading.NAN: "NaN", Reading.OUT_OF_RANGE: "out of range"}
    return obs, refused, {name: int(kinds[r]) for r, name in names.items() if kinds[r]}


def _pick_clock(clock: str, ranges_stamped: bool, actions_stamped: bool, r: np.ndarray,
                a: np.ndarray, freshness_ns: int) -> bool:
    """True: join on header stamps; False: on receive times (r, a: the header stamps)."""
    if clock == "header":
        if not (ranges_stamped and actions_stamped):
            raise BagError("clock='header' needs non-zero header stamps on the range and the "
                           "action streams (a Twist has none)")
        return True
    if clock == "receive" or not (ranges_stamped and actions_stamped):
        return False
    # Header stamps from two clocks (sim time vs wall time) never meet: use receive times then.
    if len(r) == 0 or len(a) == 0:
        return False
    return bool(a.min() <= r.max() + freshness_ns and r.min() <= a.max() + freshness_ns)


def _layouts_in_bag(bag: Bag) -> dict[int, SensorLayout]:
    from navhd.layout import SensorLayout, SensorSpec

    out: dict[int, SensorLayout] = {}
    topics = _of_type(bag, LAYOUT)
    if len(topics) > 1:
        raise BagError(f"{bag.path}: several SensorLayout topics {topics}; pass layout=")
    for topic in topics:
        for _t, msg in iter_decoded(bag, topic):
            if msg is None:
                continue
            try:
                out[int(msg.version)] = SensorLayout(tuple(
                    SensorSpec(s.frame_id, float(s.x), float(s.y), float(s.yaw),
                               float(s.field_of_view), float(s.min_range), float(s.max_range))
                    for s in msg.sensors), version=int(msg.version))
            except (ValueError, TypeError) as err:
                raise BagError(f"{bag.path}: SensorLayout v{msg.version} is invalid: {err}") \
                    from None
    return out


def _array_frames(
    bag: Bag, topic: str, fixed_layout: SensorLayout | None, invalid: Counter[str],
) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, list[SensorLayout | None],
           SensorLayout, bool]:
    layouts: dict[int, SensorLayout] = {} if fixed_layout is not None else _layouts_in_bag(bag)
    if fixed_layout is None and not layouts:
        raise BagError(f"{bag.path}: no SensorLayout message to normalize {topic} with; "
                       "pass layout=")
    recv: list[int] = []
    head: list[int] = []
    status: list[int] = []
    rows: list[np.ndarray] = []
    row_layouts: list[SensorLayout | None] = []
    first = fixed_layout or layouts[max(layouts)]
    d = len(first)
    stamped = True
    for t, msg in iter_decoded(bag, topic):
        recv.append(t)
        if msg is None:
            invalid["undecodable frame"] += 1
            head.append(t)
            status.append(_INVALID)
            rows.append(np.full(d, np.nan))
            row_layouts.append(None)
            continue
        stamp = _stamp_ns(msg)
        stamped &= stamp != 0
        head.append(stamp)
        layout = fixed_layout or layouts.get(int(msg.layout_version))
        r = np.asarray(msg.ranges, dtype=np.float64)
        if layout is None:
            reason = "unknown layout version"
        elif len(r) != len(layout) or len(layout) != d:
            reason = "wrong length"
        else:
            status.append(OK)
            rows.append(r)
            row_layouts.append(layout)
            continue
        invalid[reason] += 1
        status.append(_INVALID)
        rows.append(np.full(d, np.nan))
        row_layouts.append(None)
    frame_t = {"receive": np.asarray(recv, np.int64), "header": np.asarray(head, np.int64)}
    return (frame_t, np.asarray(status, np.int8), np.asarray(rows).reshape(-1, d),
            row_layouts, first, stamped and bool(recv))


def _sensor_layout_for(bag: Bag, topics: list[str], fixed_layout: SensorLayout | None,
                       ) -> tuple[SensorLayout, list[str]]:
    """The layout, and for each of its sensors the topic that carries it."""
    from navhd.layout import SensorLayout, SensorSpec

    by_name = {t.rsplit("/", 1)[-1]: t for t in topics}
    layout = fixed_layout
    if layout is None:
        layouts = _layouts_in_bag(bag)
        layout = layouts[max(layouts)] if layouts else None
    if layout is not None:
        missing = [f for f in layout.frame_ids if f not in by_name]
        if missing:
            raise BagError(f"{bag.path}: the layout's sensors {missing} have no Range topic "
                           f"among {sorted(topics)}")
        return layout, [by_name[f] for f in layout.frame_ids]
    specs: list[SensorSpec] = []
    for name in sorted(by_name):
        msg = next((m for _t, m in iter_decoded(bag, by_name[name]) if m is not None), None)
        if msg is None:
            raise BagError(f"{bag.path}: {by_name[name]} holds no decodable Range message")
        fov = float(msg.field_of_view)
        try:
            specs.append(SensorSpec(name, 0.0, 0.0, 0.0,
                                    fov if 0 < fov < math.pi else 0.6,
                                    float(msg.min_range), float(msg.max_range)))
        except ValueError as err:
            raise BagError(f"{bag.path}: {by_name[name]}: {err}; pass layout=") from None
    layout = SensorLayout(tuple(specs))
    return layout, [by_name[n] for n in layout.frame_ids]


def _sensor_streams(
    bag: Bag, topics: list[str], fixed_layout: SensorLayout | None, invalid: Counter[str],
) -> tuple[SensorLayout, dict[str, list[tuple[np.ndarray, np.ndarray]]], bool]:
    """Per sensor, in layout order, its readings on both clocks."""
    layout, ordered = _sensor_layout_for(bag, topics, fixed_layout)
    streams: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {"receive": [], "header": []}
    stamped = True
    for topic in ordered:
        recv: list[int] = []
        head: list[int] = []
        vals: list[float] = []
        for t, msg in iter_decoded(bag, topic):
            if msg is None:
                invalid["undecodable reading"] += 1
                continue
            value = float(msg.range)  # judged in the frame, by the FrameGuard
            stamp = _stamp_ns(msg)
            stamped &= stamp != 0
            recv.append(t)
            head.append(stamp)
            vals.append(value)
        streams["receive"].append((np.asarray(recv, np.int64), np.asarray(vals)))
        streams["header"].append((np.asarray(head, np.int64), np.asarray(vals)))
    return layout, streams, stamped


def _action_stream(
    bag: Bag, topic: str, primitives: tuple[np.ndarray, float], invalid: Counter[str],
) -> tuple[dict[str, np.ndarray], np.ndarray, bool]:
    kind = bag.all_topics[topic]
    recv: list[int] = []
    head: list[int] = []
    values: list[int] = []
    lin: list[float] = []
    ang: list[float] = []
    stamped = kind != TWIST
    for t, msg in iter_decoded(bag, topic):
        if msg is None:
            invalid["undecodable action"] += 1
            continue
        if kind == ACTION:
            if int(msg.action) >= NUM_ACTIONS:
                invalid["undecodable action"] += 1
                continue
            failsafe = int(getattr(msg, "reason", 0)) in FAILSAFE_REASONS
            values.append(_FAILSAFE_LABEL if failsafe else int(msg.action))
        else:
            twist = msg.twist if kind == TWIST_STAMPED else msg
            lin.append(float(twist.linear.x))
            ang.append(float(twist.angular.z))
        recv.append(t)
        if stamped:
            stamp = _stamp_ns(msg)
            stamped &= stamp != 0
            head.append(stamp)
    if kind == ACTION:
        labels = np.asarray(values, np.int64)
    else:
        ok = np.isfinite(lin) & np.isfinite(ang)
        invalid["undecodable action"] += int((~ok).sum())
        labels = np.asarray(
            twist_to_action(np.asarray(lin)[ok], np.asarray(ang)[ok], *primitives), np.int64)
        recv = list(np.asarray(recv, np.int64)[ok])
        head = list(np.asarray(head, np.int64)[ok]) if stamped else []
    times = {"receive": np.asarray(recv, np.int64),
             "header": np.asarray(head if stamped else recv, np.int64)}
    return times, labels, stamped and bool(recv)


# ---------------------------------------------------------------- transitions


def read_transitions(
    paths: str | Path | Iterable[str | Path],
    *,
    topic: str | None = None,
    on_damage: str = "warn",
    stats: dict[str, Any] | None = None,
) -> TransitionArrays:
    """DQN replay data from the Transition topic of one or more recordings.

    Transitions with NaN/Inf or out-of-[0, 1] states, a width other than the first one's, or an
    action outside [0, NUM_ACTIONS) are dropped and counted (`dropped_invalid`).

    Args:
        paths: bag folders and/or bare .mcap/.db3 files.
        topic: the navhd_msgs/Transition topic; found by type when None (two are ambiguous).
        on_damage: "warn" or "raise", as in `read_imitation`.
        stats: a dict to fill with counts (transitions, dropped_invalid, per_bag).

    Returns:
        `navhd.learn.data.TransitionArrays` (obs, actions, rewards, next_obs, terminated,
        truncated), in receive order, bag after bag.
    """
    from navhd.learn.data import TransitionArrays

    parts: list[list[Msg]] = []
    per_bag: list[dict[str, Any]] = []
    width: int | None = None
    for path in expand_paths(paths):
        bag = open_bag(path, {TRANSITION})
        _report_damage(bag, on_damage)
        chosen = topic
        if chosen is None:
            found = _of_type(bag, TRANSITION)
            if len(found) != 1:
                raise BagError(f"{bag.path}: {'several' if found else 'no'} Transition topics "
                               f"{found or bag.all_topics}; pass topic=")
            chosen = found[0]
        elif bag.all_topics.get(chosen) != TRANSITION:
            raise BagError(f"{bag.path}: {chosen!r} is not a Transition topic here")
        check_definition(bag, chosen)
        rows: list[Msg] = []
        dropped: Counter[str] = Counter()
        for _t, msg in iter_decoded(bag, chosen):
            if msg is None:
                dropped["undecodable"] += 1
                continue
            reason = _transition_problem(msg, width)
            if reason:
                dropped[reason] += 1
                continue
            width = len(msg.state)
            rows.append(msg)
        parts.append(rows)
        per_bag.append({"path": str(bag.path), "topic": chosen, "transitions": len(rows),
                        "dropped_invalid": sum(dropped.values()), "invalid_reasons":
                        dict(dropped), "damage": list(bag.damage), "distro": bag.distro})
    msgs = [m for rows in parts for m in rows]
    if stats is not None:
        stats.update(transitions=len(msgs), per_bag=per_bag,
                     dropped_invalid=sum(b["dropped_invalid"] for b in per_bag))
    if not msgs:
        raise BagError("no usable transitions in " + ", ".join(b["path"] for b in per_bag))
    return TransitionArrays(
        np.asarray([m.state for m in msgs], np.float32),
        np.asarray([m.action for m in msgs], np.int64),
        np.asarray([m.reward for m in msgs], np.float32),
        np.asarray([m.next_state for m in msgs], np.float32),
        np.asarray([m.terminated for m in msgs], bool),
        np.asarray([m.truncated for m in msgs], bool),
    )


def _transition_problem(msg: Msg, width: int | None) -> str | None:
    s = np.asarray(msg.state, np.float64)
    n = np.asarray(msg.next_state, np.float64)
    if len(s) == 0 or len(n) != len(s) or (width is not None and len(s) != width):
        return "wrong length"
    if not (np.isfinite(s).all() and np.isfinite(n).all() and math.isfinite(msg.reward)):
        return "NaN/Inf"
    if s.min() < 0 or s.max() > 1 or n.min() < 0 or n.max() > 1:
        return "not normalized"
    if int(msg.action) >= NUM_ACTIONS:
        return "action out of range"
    return None
