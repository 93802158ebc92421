"""navhd.bags datasets from synthetic rosbag2 files written with rosbags (no ROS process).

The per-sensor bags are built so that every count is known by hand: the exact frames, stale and
incomplete drops, and labels of the as-of join (see `navhd.bags.join`).
"""
from __future__ import annotations

import math
import sqlite3

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import StoragePlugin, Writer

from navhd.bags import BagError, join_sensors, read_imitation, read_transitions
from navhd.ros_types import typestore

MS = 1_000_000
STORAGE = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
MAXR = [2.0, 4.0, 6.0]
NAMES = ["sonar_a", "sonar_b", "sonar_c"]


# ------------------------------------------------------------------ message builders


def header(store, ns: int, frame_id: str = "base_link"):
    time = store.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    return store.types["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)


def range_msg(store, ns, value, sensor, max_range):
    fields = dict(header=header(store, ns, sensor), radiation_type=0, field_of_view=0.5,
                  min_range=0.1, max_range=max_range, range=value)
    if "variance" in [f[0] for f in store.fielddefs["sensor_msgs/msg/Range"][1]]:
        fields["variance"] = 0.0
    return store.types["sensor_msgs/msg/Range"](**fields)


def action_msg(store, ns, action, source=3, reason=5):
    return store.types["navhd_msgs/msg/Action"](
        header=header(store, ns), action=action, scores=np.full(4, np.nan, np.float32),
        model_version=0, source=source, reason=reason)


def layout_msg(store, maxr=MAXR, names=NAMES, version=1):
    info = store.types["navhd_msgs/msg/SensorInfo"]
    sensors = [info(frame_id=n, x=0.0, y=0.0, yaw=0.3 * i, field_of_view=0.5, min_range=0.1,
                    max_range=m) for i, (n, m) in enumerate(zip(names, maxr, strict=True))]
    return store.types["navhd_msgs/msg/SensorLayout"](
        header=header(store, 1), version=version, sensors=sensors)


def array_msg(store, ns, ranges, version=1):
    return store.types["navhd_msgs/msg/RangeArray"](
        header=header(store, ns), layout_version=version,
        ranges=np.asarray(ranges, dtype=np.float32))


def twist_msg(store, v, w):
    vec = store.types["geometry_msgs/msg/Vector3"]
    return store.types["geometry_msgs/msg/Twist"](linear=vec(x=v, y=0.0, z=0.0),
                                                  angular=vec(x=0.0, y=0.0, z=w))


def write_bag(path, messages, storage="mcap", distro="jazzy"):
    """messages: (topic, msgtype, receive_ns, rosbags message) in any order."""
    store = typestore(distro)
    with Writer(path, version=9, storage_plugin=STORAGE[storage]) as writer:
        conns = {}
        for topic, msgtype, ns, msg in sorted(messages, key=lambda m: m[2]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conns[topic], ns, store.serialize_cdr(msg, msgtype))
    return path


def as_humble_sqlite(bag):
    """Make a rosbags SQLite3 bag look like Humble's: no message definitions, version 5."""
    (db,) = bag.glob("*.db3")
    with sqlite3.connect(db) as conn:
        conn.execute("DROP TABLE message_definitions")
        conn.execute("DROP TABLE schema")
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    info["version"] = 5
    info.pop("ros_distro", None)
    for t in info["topics_with_message_count"]:
        t["topic_metadata"].pop("type_description_hash", None)
        t["topic_metadata"]["offered_qos_profiles"] = ""
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))


# ------------------------------------------------------------------ RangeArray + Action


def sim_like_messages(store, frames=10, period_ms=200, lag_ms=3):
    """A RangeArray every period, each answered `lag_ms` later by an Action stamped like it."""
    msgs = [("/microbot/sensor_layout", "navhd_msgs/msg/SensorLayout", 1, layout_msg(store))]
    for k in range(frames):
        t = (1000 + k * period_ms) * MS
        ranges = [0.5 + 0.1 * k, math.inf if k % 3 == 0 else 1.0, -math.inf if k == 4 else 3.0]
        msgs.append(("/microbot/range_array", "navhd_msgs/msg/RangeArray", t + MS,
                     array_msg(store, t, ranges)))
        msgs.append(("/microbot/action", "navhd_msgs/msg/Action", t + lag_ms * MS,
                     action_msg(store, t, k % 4)))
    return msgs


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_range_array_pairs_with_header_clock(tmp_path, storage):
    store = typestore("jazzy")
    bag = write_bag(tmp_path / "b", sim_like_messages(store), storage)
    obs, actions, stats = read_imitation(bag)
    assert obs.dtype == np.float32 and actions.dtype == np.int64
    assert obs.shape == (10, 3) and stats["frames"] == 10
    assert actions.tolist() == [k % 4 for k in range(10)]
    assert stats["clock"] == "header" and stats["range_source"] == "array"
    np.testing.assert_allclose(obs[:, 0], (0.5 + 0.1 * np.arange(10)) / 2.0, rtol=1e-6)
    assert obs[0, 1] == 1.0 and obs[1, 1] == pytest.approx(0.25)  # +Inf is far
    assert obs[4, 2] == 0.0 and obs[5, 2] == pytest.approx(0.5)   # -Inf is too close
    assert stats["sensor_order"] == NAMES


def test_failsafe_stops_are_not_demonstrations(tmp_path):
    store = typestore("jazzy")
    msgs = sim_like_messages(store)
    stale = {(1000 + k * 200) * MS for k in (1, 2)}  # frames 1 and 2 got the policy's stale STOP
    for i, (topic, kind, t, msg) in enumerate(msgs):
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        if topic.endswith("/action") and stamp in stale:
            msgs[i] = (topic, kind, t, action_msg(store, stamp, 0, source=0, reason=2))
    obs, actions, stats = read_imitation(write_bag(tmp_path / "b", msgs))
    assert stats["dropped_failsafe"] == 2 and stats["frames"] == 8
    assert actions.tolist() == [k % 4 for k in range(10) if k not in (1, 2)]


def test_receive_clock_labels_each_frame_with_the_action_before_it(tmp_path):
    """On receive times the answer to frame k arrives after frame k: frame k gets action k-1."""
    store = typestore("jazzy")
    bag = write_bag(tmp_path / "b", sim_like_messages(store))
    _obs, actions, stats = read_imitation(bag, clock="receive")
    assert stats["dropped_unlabeled"] == 1  # the first frame: no action yet
    assert actions.tolist() == [(k - 1) % 4 for k in range(1, 10)]


def test_bad_frames_are_dropped_and_counted(tmp_path):
    store = typestore("jazzy")
    msgs = sim_like_messages(store)
    t = 5000 * MS
    msgs += [
        ("/microbot/range_array", "navhd_msgs/msg/RangeArray", t, array_msg(store, t,
                                                                            [math.nan] * 3)),
        ("/microbot/range_array", "navhd_msgs/msg/RangeArray", t + 10 * MS,
         array_msg(store, t + 10 * MS, [1.0, 1.0])),                        # wrong length
        ("/microbot/range_array", "navhd_msgs/msg/RangeArray", t + 20 * MS,
         array_msg(store, t + 20 * MS, [1.0, 1.0, 1.0], version=9)),        # unknown layout
        ("/microbot/range_array", "navhd_msgs/msg/RangeArray", t + 30 * MS,
         array_msg(store, t + 30 * MS, [-2.0, -2.0, 1.0])),                 # negative: unknown
        ("/microbot/range_array", "navhd_msgs/msg/RangeArray", t + 40 * MS,
         array_msg(store, t + 40 * MS, [1.0, 1.0, 1.0])),                   # no action in force
    ]
    _obs, actions, stats = read_imitation(write_bag(tmp_path / "b", msgs), max_unknown=1)
    assert stats["frames"] == 10 and len(actions) == 10
    assert stats["dropped_unknown"] == 2  # what a policy with max_unknown=1 refuses
    assert stats["unknown_readings"] == {"NaN": 3, "out of range": 2}
    assert stats["dropped_invalid"] == 2
    assert stats["invalid_reasons"] == {"wrong length": 1, "unknown layout version": 1}
    assert stats["dropped_unlabeled"] == 1


def test_range_array_needs_a_layout(tmp_path):
    from navhd.layout import SensorLayout, SensorSpec

    store = typestore("jazzy")
    msgs = [m for m in sim_like_messages(store) if "layout" not in m[0]]
    bag = write_bag(tmp_path / "b", msgs)
    with pytest.raises(BagError, match="no SensorLayout"):
        read_imitation(bag)
    layout = SensorLayout(tuple(SensorSpec(n, 0.0, 0.0, 0.0, max_range=1.0) for n in NAMES))
    obs, _a, _s = read_imitation(bag, layout=layout)
    assert obs[0, 0] == pytest.approx(0.5)  # 0.5 m / 1.0 m: the given layout's max range


def test_ambiguous_topics_raise_with_their_names(tmp_path):
    store = typestore("jazzy")
    msgs = sim_like_messages(store)
    msgs += [(t.replace("microbot", "other"), ty, ns, m) for t, ty, ns, m in msgs
             if "range_array" in t or "action" in t]
    bag = write_bag(tmp_path / "b", msgs)
    with pytest.raises(BagError, match="several RangeArray.*/microbot/range_array"):
        read_imitation(bag)
    with pytest.raises(BagError, match="several navhd_msgs/msg/Action.*/other/action"):
        read_imitation(bag, range_topic="/microbot/range_array")
    _o, actions, stats = read_imitation(bag, range_topic="/other/range_array",
                                        action_topic="/microbot/action")
    assert stats["frames"] == 10 and stats["action_topic"] == "/microbot/action"


def test_several_bags_concatenate(tmp_path):
    store = typestore("jazzy")
    a = write_bag(tmp_path / "a", sim_like_messages(store, frames=4), "mcap")
    b = write_bag(tmp_path / "b", sim_like_messages(store, frames=6), "sqlite3")
    obs, actions, stats = read_imitation([a, b])
    assert len(obs) == 10 and stats["bags"] == 2
    assert [s["frames"] for s in stats["per_bag"]] == [4, 6]
    assert actions.tolist() == [0, 1, 2, 3, 0, 1, 2, 3, 0, 1]


# ------------------------------------------------------------------ per-sensor Range: as-of join


T0 = 1_000 * MS  # header stamps start at 1 s: a zero stamp means "no stamp"


def staggered_sensor_messages(store, ns_prefix="/robot", stamp_offset=T0):
    """3 sonars at 10 Hz, sensor i at k*100 + 10*i ms, receive 1 ms later; sonar_c first
    reports at k=1 and is silent for k = 8..12; one extra sonar_a reading at 2000 ms.
    Actions at 5 Hz: action j = j % 4 at 200*j ms.

    By the rule in navhd.bags.join: k=0 closes INCOMPLETE (c never seen); k=1..7 OK (7);
    k=8, 9 OK on c's old reading (90, 190 ms old); k=10, 11, 12 STALE (>250 ms); k=13..19 OK
    (7); the lone reading at 2000 ms makes an INCOMPLETE tail. 16 frames, 3 stale, 2 incomplete.
    """
    msgs = []
    for k in range(20):
        for i, (name, maxr) in enumerate(zip(NAMES, MAXR, strict=True)):
            if name == "sonar_c" and (k == 0 or 8 <= k <= 12):
                continue
            t = (k * 100 + 10 * i) * MS
            msgs.append((f"{ns_prefix}/range/{name}", "sensor_msgs/msg/Range", t + MS,
                         range_msg(store, t + stamp_offset, 0.1 * (i + 1) + 0.01 * k, name,
                                   maxr)))
    t = 2000 * MS
    msgs.append((f"{ns_prefix}/range/sonar_a", "sensor_msgs/msg/Range", t + MS,
                 range_msg(store, t + stamp_offset, 1.0, "sonar_a", MAXR[0])))
    for j in range(11):
        msgs.append((f"{ns_prefix}/action", "navhd_msgs/msg/Action", 200 * j * MS + MS,
                     action_msg(store, 200 * j * MS + stamp_offset, j % 4, source=2)))
    return msgs


def expected_frame_times_ms():
    ok = [k * 100 + 20 for k in range(1, 8)] + [810, 910] + [k * 100 + 20 for k in range(13, 20)]
    return ok


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("distro", ["jazzy", "humble"])
def test_per_sensor_asof_join_counts_and_labels(tmp_path, storage, distro):
    store = typestore(distro)
    bag = write_bag(tmp_path / "b", staggered_sensor_messages(store), storage, distro)
    if distro == "humble" and storage == "sqlite3":
        as_humble_sqlite(bag)
    obs, actions, stats = read_imitation(bag, freshness=0.25)
    assert stats["distro"] == distro and stats["clock"] == "header"
    assert stats["range_source"] == "sensors"
    assert stats["frames"] == 16
    assert stats["dropped_stale"] == 3
    assert stats["dropped_incomplete"] == 2
    assert stats["dropped_unknown"] == stats["dropped_invalid"] == stats["dropped_unlabeled"] == 0
    assert stats["other_distro_decodes"] == 0
    times = np.array(expected_frame_times_ms())
    assert actions.tolist() == ((times // 200) % 4).tolist()
    # Layout from the Range messages themselves: topic-name order, their max_range.
    assert stats["sensor_order"] == NAMES
    k = np.array([1, 2, 3, 4, 5, 6, 7, 8, 9, 13, 14, 15, 16, 17, 18, 19])
    np.testing.assert_allclose(obs[:, 0], (0.1 + 0.01 * k) / 2.0, rtol=1e-5)
    c_k = np.where((k == 8) | (k == 9), 7, k)  # frames 8, 9 reuse sonar_c's k=7 reading
    np.testing.assert_allclose(obs[:, 2], (0.3 + 0.01 * c_k) / 6.0, rtol=1e-5)


def test_per_sensor_layout_order_and_freshness(tmp_path):
    """A layout fixes the order; a wider freshness keeps the frames the narrow one drops."""
    from navhd.layout import SensorLayout, SensorSpec

    store = typestore("jazzy")
    bag = write_bag(tmp_path / "b", staggered_sensor_messages(store))
    layout = SensorLayout(tuple(SensorSpec(n, 0.0, 0.0, 0.0, min_range=0.1, max_range=10.0)
                                for n in reversed(NAMES)))
    obs, _a, stats = read_imitation(bag, layout=layout, freshness=0.25)
    assert stats["sensor_order"] == list(reversed(NAMES)) and stats["frames"] == 16
    assert obs[0, 2] == pytest.approx((0.1 + 0.01) / 10.0)
    _o, _a, wide = read_imitation(bag, freshness=1.0)
    assert wide["frames"] == 19 and wide["dropped_stale"] == 0
    missing = SensorLayout((*layout.sensors, SensorSpec("sonar_z", 0, 0, 0)))
    with pytest.raises(BagError, match="sonar_z"):
        read_imitation(bag, layout=missing)


@pytest.mark.parametrize("stamp_offset", [0, 3600 * 10**9])
def test_receive_clock_when_header_stamps_are_missing_or_elsewhere(tmp_path, stamp_offset):
    """Zero stamps, or stamps of another clock (sim time vs wall time): receive times."""
    store = typestore("jazzy")
    msgs = staggered_sensor_messages(store, stamp_offset=T0)
    # Re-stamp the actions only: the ranges keep T0, the actions get another clock.
    msgs = [(t, ty, ns, action_msg(store, (ns - MS + stamp_offset) if stamp_offset else 0,
                                   m.action, 2) if ty.endswith("Action") else m)
            for t, ty, ns, m in msgs]
    _o, actions, stats = read_imitation(write_bag(tmp_path / "b", msgs), freshness=0.25)
    assert stats["clock"] == "receive" and stats["frames"] == 16
    times = np.array(expected_frame_times_ms()) + 1  # receive = stamp + 1 ms
    assert actions.tolist() == ((times // 200) % 4).tolist()
    # Forced onto header stamps: refused (zero stamps) or nothing joins (two clocks).
    with pytest.raises(BagError, match="non-zero header stamps" if not stamp_offset
                       else "no training pairs"):
        read_imitation(write_bag(tmp_path / "c", msgs), clock="header", freshness=0.25)


def test_nan_reading_is_unknown_as_the_policy_sees_it(tmp_path):
    """One NaN: the policy holds that sensor's last value (kept); with max_unknown=0 it refuses
    the frame (dropped)."""
    store = typestore("jazzy")
    msgs = staggered_sensor_messages(store)
    topic, ty, ns, m = msgs[10]
    assert m.header.frame_id == "sonar_c" and m.range == pytest.approx(0.33)  # frame k=3
    stamp = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
    msgs[10] = (topic, ty, ns, range_msg(store, stamp, math.nan, m.header.frame_id,
                                         m.max_range))
    bag = write_bag(tmp_path / "b", msgs)
    obs, _a, stats = read_imitation(bag, freshness=0.25)
    assert stats["dropped_unknown"] == 0 and stats["frames"] == 16
    assert stats["unknown_readings"] == {"NaN": 1}
    assert obs[2, 2] == obs[1, 2] == pytest.approx(0.32 / 6.0)  # k=3 holds k=2's sonar_c
    _o, _a, strict = read_imitation(bag, freshness=0.25, max_unknown=0)
    assert strict["dropped_unknown"] == 1 and strict["frames"] == 15


def twist_stamped_msg(store, ns, v, w):
    return store.types["geometry_msgs/msg/TwistStamped"](header=header(store, ns),
                                                         twist=twist_msg(store, v, w))


@pytest.mark.parametrize("stamped", [False, True], ids=["Twist", "TwistStamped"])
def test_cmd_vel_maps_to_the_nearest_primitive(tmp_path, stamped):
    from navhd import robot

    store = typestore("jazzy")
    msgs = [m for m in staggered_sensor_messages(store) if not m[0].endswith("action")]
    b = robot.WHEEL_BASE
    for j in range(11):
        vl, vr = robot.ACTION_WHEELS[j % 4]
        v, w = (vl + vr) / 2 + 0.01, (vr - vl) / b - 0.05  # a little off, as a driver sends
        if stamped:
            msgs.append(("/robot/cmd_vel", "geometry_msgs/msg/TwistStamped", 200 * j * MS + MS,
                         twist_stamped_msg(store, 200 * j * MS + T0, v, w)))
        else:
            msgs.append(("/robot/cmd_vel", "geometry_msgs/msg/Twist", 200 * j * MS,
                         twist_msg(store, v, w)))
    _obs, actions, stats = read_imitation(write_bag(tmp_path / "b", msgs), freshness=0.25)
    assert stats["clock"] == ("header" if stamped else "receive")
    assert stats["action_topic"] == "/robot/cmd_vel"
    # On receive times the frames sit 1 ms later; same labels as the Action bag.
    times = np.array(expected_frame_times_ms()) + (0 if stamped else 1)
    assert actions.tolist() == ((times // 200) % 4).tolist()


def test_two_sensor_namespaces_are_ambiguous(tmp_path):
    store = typestore("jazzy")
    msgs = staggered_sensor_messages(store) + [
        m for m in staggered_sensor_messages(store, "/other") if "range" in m[0]]
    bag = write_bag(tmp_path / "b", msgs)
    with pytest.raises(BagError, match="several namespaces"):
        read_imitation(bag)
    _o, _a, stats = read_imitation(bag, range_topic="/other/range", freshness=0.25)
    assert stats["frames"] == 16


def test_join_agrees_with_the_live_synchronizer():
    """On healthy streams the offline join emits the frames RangeSync emits live."""
    from navhd.range_sync import RangeSync

    rng = np.random.default_rng(0)
    streams, events = [], []
    for i in range(4):
        t = np.arange(50) * 200 * MS + i * 7 * MS + rng.integers(0, 3 * MS, 50)
        v = rng.uniform(0.2, 3.0, 50)
        streams.append((t, v))
        events += [(int(tt), i, float(vv)) for tt, vv in zip(t, v, strict=True)]
    frames = join_sensors(streams, freshness_ns=150 * MS)
    sync = RangeSync([f"s{i}" for i in range(4)], window=0.15)
    live = [out for t, i, v in sorted(events) if (out := sync.add(f"s{i}", t / 1e9, v))]
    assert (frames.status == 0).sum() == len(live) == 50
    np.testing.assert_allclose(frames.times / 1e9, [s for s, _r in live])
    np.testing.assert_allclose(frames.ranges, np.array([r for _s, r in live]))


# ------------------------------------------------------------------ transitions


def transition_msg(store, ns, state, action, reward, next_state, terminated=False):
    return store.types["navhd_msgs/msg/Transition"](
        header=header(store, ns), state=np.asarray(state, np.float32), action=action,
        reward=reward, next_state=np.asarray(next_state, np.float32), terminated=terminated,
        truncated=False, episode=0, step=0)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_transitions_read_back_with_bad_ones_counted(tmp_path, storage):
    store = typestore("jazzy")
    msgs = []
    for k in range(6):
        s = [0.1 * k, 0.5, 1.0]
        msgs.append(("/microbot/transition", "navhd_msgs/msg/Transition", k * MS,
                     transition_msg(store, k * MS, s, k % 4, 1.0 - 101 * (k == 5),
                                    [0.1 * k + 0.05, 0.5, 1.0], terminated=k == 5)))
    msgs.append(("/microbot/transition", "navhd_msgs/msg/Transition", 10 * MS,
                 transition_msg(store, 0, [math.nan, 0, 0], 0, 1.0, [0, 0, 0])))
    msgs.append(("/microbot/transition", "navhd_msgs/msg/Transition", 11 * MS,
                 transition_msg(store, 0, [0, 0], 0, 1.0, [0, 0])))
    msgs.append(("/microbot/transition", "navhd_msgs/msg/Transition", 12 * MS,
                 transition_msg(store, 0, [0, 0, 2.0], 0, 1.0, [0, 0, 0])))
    stats: dict = {}
    data = read_transitions(write_bag(tmp_path / "b", msgs, storage), stats=stats)
    assert data.obs.shape == (6, 3) and data.next_obs.shape == (6, 3)
    assert data.actions.tolist() == [0, 1, 2, 3, 0, 1]
    assert data.rewards.tolist() == [1, 1, 1, 1, 1, -100]
    assert data.terminated.tolist() == [False] * 5 + [True]
    assert stats["dropped_invalid"] == 3
    assert stats["per_bag"][0]["invalid_reasons"] == {"NaN/Inf": 1, "wrong length": 1,
                                                      "not normalized": 1}
    data.validated(width=3)  # what the DQN learner checks


def test_transitions_load_through_the_learners_data_interface(tmp_path):
    from navhd.learn.files import load_transitions

    store = typestore("jazzy")
    msgs = [("/t", "navhd_msgs/msg/Transition", k * MS,
             transition_msg(store, k * MS, [0.5, 0.5], 1, 1.0, [0.4, 0.6])) for k in range(3)]
    data = load_transitions([write_bag(tmp_path / "b", msgs)])
    assert len(data.obs) == 3


def test_no_transition_topic_raises(tmp_path):
    store = typestore("jazzy")
    bag = write_bag(tmp_path / "b", sim_like_messages(store))
    with pytest.raises(BagError, match="no Transition"):
        read_transitions(bag)
