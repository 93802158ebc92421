"""Recorded play from a running sim trains a model: sim_node + demonstrator_node + recorder_node.

Four processes over DDS: the simulator (5x real time), the scripted demonstrator driving it, and
two recorders (MCAP and SQLite3). The bags must hold the demonstrator's choices as labels, give
the same frames through the per-sensor Range topics as through RangeArray, and hold the sim's
Transitions.
"""
from __future__ import annotations

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TOPICS = ["range_array", "range/*", "action", "sensor_layout", "transition"]
# The run's length in answered frames, not seconds: the sim's 40 ms timer slips on a busy
# machine, and a timed run then recorded as few as ~100 frames.
RUN_ACTIONS = 160


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    from recorded import recorded
    from rosgraph import NAMESPACE, listener, nodes
    from waiting import wait_for

    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, Transition

    out = tmp_path_factory.mktemp("demo_bags")
    storages = ("mcap", "sqlite3")
    recorders = [("navhd", "recorder_node", {"topics": TOPICS, "output": str(out / s),
                                             "storage": s, "discovery_period": 0.2,
                                             "flush_interval": 0.25})
                 for s in storages]
    with nodes(*recorders) as recs, listener() as lst:
        lst.subscribe(Action, ri.ACTION, ri.COMMAND_QOS)
        lst.subscribe(Transition, ri.TRANSITION, ri.TRANSITION_QOS)
        # The demonstrator first: a sim started beside it streams frames nobody answers for as
        # long as the demonstrator's imports take (seconds on a cold fresh clone).
        with nodes(("navhd", "demonstrator_node", {})) as demo:
            lst.wait_for(lambda: "waiting for" in demo[0].output, 60, "the demonstrator",
                         demo + recs)
            with nodes(("navhd_sim", "sim_node", {"time_scale": 5.0, "seed": 3})) as sim:
                drivers = demo + sim
                lst.wait_for(lambda: len(lst.messages(ri.ACTION)) >= RUN_ACTIONS, 120,
                             f"{RUN_ACTIONS} of the demonstrator's actions", drivers + recs)
                # The run is on the recorders' disks once the Action and Transition the listener
                # heard last are: waited for while their publishers live (a reliable writer that
                # exits cannot resend what a busy reader missed).
                last = {f"{NAMESPACE}/{topic}": (msg_type, stamp_of(lst.messages(topic)[-1]))
                        for topic, msg_type in ((ri.ACTION, Action), (ri.TRANSITION, Transition))}

                def holds_the_run(storage: str) -> bool:
                    held = recorded(out / storage, {t: m for t, (m, _s) in last.items()})
                    return all(stamp in {stamp_of(m) for m in held[t]}
                               for t, (_m, stamp) in last.items())

                wait_for(lambda: all(holds_the_run(s) for s in storages), 15,
                         "the run's last Action and Transition on disk in both bags",
                         drivers + recs, poll=0.25)
                assert all(p.alive() for p in drivers + recs)
    for r in recs:
        assert r.proc.returncode == 0 and "closed" in r.output, r.output
    return out


def stamp_of(msg) -> tuple[int, int]:
    return msg.header.stamp.sec, msg.header.stamp.nanosec


def key(obs: np.ndarray) -> tuple:
    """A frame's identity across topics and bags: the sim's normalized float32 state and the
    reader's metres / max_range agree to far better than 1e-4."""
    return tuple(np.round(obs.astype(np.float64), 4))


def episode_starts(bag) -> set[tuple]:
    """The first frame of every episode after the first: the state after a done Transition."""
    from navhd.bags import read_transitions

    data = read_transitions(bag)
    done = np.flatnonzero(data.terminated | data.truncated)
    return {key(data.obs[i + 1]) for i in done if i + 1 < len(data.obs)}


def unanswered_frames(bag_path) -> tuple[int, int]:
    """RangeArray frames with no Action of the same stamp: before the first answer, and after."""
    from rosgraph import NAMESPACE

    from navhd.bags import open_bag
    from navhd.bags.storage import iter_decoded
    from navhd.ros import interface as ri

    bag = open_bag(bag_path)

    def stamps(topic: str) -> list[tuple[int, int]]:
        return [(m.header.stamp.sec, m.header.stamp.nanosec)
                for _t, m in iter_decoded(bag, f"{NAMESPACE}/{topic}") if m is not None]

    frames, answered = stamps(ri.RANGE_ARRAY), set(stamps(ri.ACTION))
    first = next(i for i, f in enumerate(frames) if f in answered)
    return first, sum(f not in answered for f in frames[first:])


def test_labels_are_the_demonstrators_choices(bags):
    from navhd.bags import read_imitation
    from navhd.demonstrator import ScriptedDemonstrator

    obs, labels, stats = read_imitation(bags / "mcap")
    assert stats["range_source"] == "array" and stats["clock"] == "header"
    assert stats["frames"] >= 100, stats
    # Unlabeled: the frames sent before DDS matched the new sim with the demonstrator (0-6 on a
    # warm machine, 46 in one fresh-clone run: ~2 s); from its first answer on, it answers all.
    # After it: frames are best effort (sensor QoS), so a busy machine may lose a few between
    # the sim and the demonstrator: 4 of ~160 in one fresh-clone CI run; bound 5%, at least 3.
    startup, missed = unanswered_frames(bags / "mcap")
    assert startup <= 100 and missed <= max(3, 0.05 * stats["frames"]), (startup, missed)
    assert stats["dropped_unlabeled"] <= startup + missed, stats
    assert stats["dropped_unknown"] == stats["dropped_invalid"] == 0
    # Replay the same rules on the recorded frames, restarting the turn hysteresis where the
    # node did: at each episode's first frame, known from the bag's Transitions (the run may
    # end none). Measured: every choice replayed, in 5 runs. A few may still differ: frames the
    # recorder missed, and an episode end reaching the node after the next frame (two topics,
    # no order between them).
    demo = ScriptedDemonstrator(stats["layout"])
    starts = episode_starts(bags / "mcap")
    replayed = []
    for o in obs:
        if key(o) in starts:
            demo.reset()
        replayed.append(demo.act(o, normalized=True))
    assert (np.array(replayed) == labels).mean() >= 0.9
    assert len(set(labels.tolist())) >= 2  # it turned as well as drove on


def test_per_sensor_topics_give_the_same_frames(bags):
    from navhd.bags import read_imitation

    obs, labels, _s = read_imitation(bags / "mcap")
    sensor_obs, sensor_labels, stats = read_imitation(bags / "mcap",
                                                      range_topic="/navhd_test/range")
    assert stats["range_source"] == "sensors" and stats["clock"] == "header"
    from navhd.layout import default_layout

    # The order is the bag's SensorLayout's (not the topics' names): the sim's default layout.
    assert stats["sensor_order"] == list(default_layout().frame_ids)
    rows = {key(o): (i, a) for i, (o, a) in enumerate(zip(obs, labels, strict=True))}
    found = [rows.get(key(o)) for o in sensor_obs]
    assert sum(f is not None for f in found) >= len(sensor_obs) - 5
    assert all(f[1] == a for f, a in zip(found, sensor_labels, strict=True) if f is not None)
    # The recorder finds `range/*` by polling the graph (every 0.2 s here), so it may start a few
    # frames after range_array; from the first frame both hold, they hold the same run.
    first = min(f[0] for f in found if f is not None)
    assert first <= 15, first
    assert abs(len(sensor_obs) - (len(obs) - first)) <= 5, (len(sensor_obs), len(obs), first)


def test_sqlite3_bag_holds_the_same_run(bags):
    from navhd.bags import read_imitation, read_transitions

    pairs = {}
    for storage in ("mcap", "sqlite3"):
        obs, labels, _stats = read_imitation(bags / storage)
        pairs[storage] = {(key(o), int(a)) for o, a in zip(obs, labels, strict=True)}
    # The two recorders match the sim's best-effort range_array a moment apart at start-up
    # (DDS discovery on a busy machine); from then on they hold the same frames and labels.
    common = pairs["mcap"] & pairs["sqlite3"]
    assert len(common) >= min(len(p) for p in pairs.values()) - 3
    assert len(common) >= 80
    for storage in ("mcap", "sqlite3"):
        data = read_transitions(bags / storage).validated(width=8)
        assert len(data.obs) >= 100


# `navhd train --algo imitation --data BAG` on such bags (MCAP and SQLite3) is
# tests/test_bag_imitation.py, through `navhd record`.


def test_demonstrator_node_answers_each_fitting_frame_and_skips_the_rest():
    """Frames from this test: answers equal the in-process rules; misfits are skipped, logged."""
    from rosgraph import listener, nodes
    from waiting import resend_until

    from navhd.demonstrator import ScriptedDemonstrator
    from navhd.layout import default_layout
    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, RangeArray, SensorInfo, SensorLayout

    layout = default_layout()
    msg = SensorLayout(version=layout.version, sensors=[
        SensorInfo(frame_id=s.frame_id, x=s.x, y=s.y, yaw=s.yaw, field_of_view=s.fov,
                   min_range=s.min_range, max_range=s.max_range) for s in layout.sensors])
    rng = np.random.default_rng(7)
    frames = [rng.uniform(0.1, 2.0, 8) for _ in range(12)]
    frames[3][0] = float("nan")  # invalid reading: the rules read it as no echo
    frames[5][0] = -float("inf")  # too close ahead: it must turn
    with nodes(("navhd", "demonstrator_node", {})) as procs, listener() as lst:
        lst.subscribe(Action, ri.ACTION, ri.COMMAND_QOS)
        lst.publisher(SensorLayout, ri.SENSOR_LAYOUT, ri.LATCHED_QOS).publish(msg)
        pub = lst.publisher(RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS)
        lst.wait_for(lambda: "driving with layout" in procs[0].output, 60, "the layout", procs)

        def frame(ranges, version=layout.version, sec=0, nanosec=0):
            msg = RangeArray(layout_version=version, ranges=[float(r) for r in ranges])
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
            return msg

        def answered(sec: int) -> list:
            return [a for a in lst.messages(ri.ACTION) if a.header.stamp.sec == sec]

        # Until a probe is answered the match may be one-sided (best effort drops the frames).
        # Everything ahead is clear in a probe: no turn starts, the rules' state stays fresh.
        probes = iter(range(10**6))
        resend_until(lambda: pub.publish(frame([4.0] * 8, nanosec=next(probes))),
                     lambda: answered(0), 30, "an answer to a probe", procs)
        pub.publish(frame([1.0] * 5, sec=1))              # wrong length
        pub.publish(frame([1.0] * 8, version=9, sec=2))   # another layout
        for i, ranges in enumerate(frames):
            # one at a time, each resent until answered (the sensor queue keeps 5)
            resend_until(lambda r=ranges, s=100 + i: pub.publish(frame(r, sec=s)),
                         lambda s=100 + i: answered(s), 10, f"the answer to frame {i}", procs,
                         period=2.0)
        lst.wait_for(lambda: "frames fit again after" in procs[0].output, 10,
                     "the end of the bad run logged", procs)
    answers = {a.header.stamp.sec: a for a in lst.messages(ri.ACTION)}
    assert 1 not in answers and 2 not in answers
    assert procs[0].output.count("not answering") == 1  # one line for the run of bad frames
    demo = ScriptedDemonstrator(layout)
    for i, ranges in enumerate(frames):
        expected = demo.act(np.asarray(ranges, np.float64), normalized=False)
        got = answers[100 + i]
        assert got.action == expected, i
        assert got.source == Action.SOURCE_DEMONSTRATOR
        assert got.reason == Action.REASON_COMMANDED
    assert answers[105].action in (Action.FORWARD_LEFT, Action.FORWARD_RIGHT)
