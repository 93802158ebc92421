"""policy_node in its own process, fed by this test over DDS: decisions, fail-safe, hot swap."""

from __future__ import annotations

import math
import zlib

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.fixture
def policy(untrained_checkpoint):
    from rosgraph import listener, nodes

    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, ModelUpdate, RangeArray

    # unsigned hot swap (the development switch); signed updates: tests/test_policy_security.py
    params = {"model": str(untrained_checkpoint), "timeout": 0.5, "max_unknown": 2,
              "allow_unsigned_models": True}
    with nodes(("navhd", "policy_node", params)) as procs, listener() as lst:
        lst.subscribe(Action, ri.ACTION, ri.COMMAND_QOS)
        lst.frames = lst.publisher(RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS)
        lst.updates = lst.publisher(ModelUpdate, ri.MODEL_UPDATE, ri.LATCHED_QOS)
        lst.procs = procs
        wait_until_answering(lst, procs, 60)  # policy_node imports torch: slow when cold
        yield lst


def wait_until_answering(lst, procs, timeout: float) -> None:
    """Until the node is up and hears `lst.frames`: it answers a frame (resent, best effort)
    with an action that is not a STALE heartbeat."""
    from waiting import resend_until

    from navhd_msgs.msg import Action, RangeArray

    def send() -> None:
        frame = RangeArray(layout_version=1, ranges=[1.0] * 8)
        frame.header.stamp = lst.node.get_clock().now().to_msg()
        lst.frames.publish(frame)

    resend_until(
        send,
        lambda: any(a.reason != Action.REASON_STALE for a in lst.messages("action")),
        timeout,
        "a first action",
        procs,
    )


def answers_to(lst, ranges, layout_version=1, n=1):
    """Publish a frame and return the Action(s) that answer it (matched by stamp)."""
    from navhd_msgs.msg import RangeArray

    frame = RangeArray(layout_version=layout_version, ranges=[float(r) for r in ranges])
    frame.header.stamp = lst.node.get_clock().now().to_msg()
    lst.frames.publish(frame)
    stamp = (frame.header.stamp.sec, frame.header.stamp.nanosec)

    def answered():
        return [
            a
            for a in lst.messages("action")
            if (a.header.stamp.sec, a.header.stamp.nanosec) == stamp
        ]

    lst.wait_for(lambda: len(answered()) >= n, 10, f"the answer to {list(ranges)}", lst.procs)
    return answered()[0]


def test_clean_frames_get_greedy_actions_with_scores(policy):
    from navhd_msgs.msg import Action

    action = answers_to(policy, [2.0] * 8)
    assert action.reason == Action.REASON_GREEDY and action.source == Action.SOURCE_POLICY
    assert all(math.isfinite(s) for s in action.scores)
    assert action.action == max(range(4), key=lambda a: action.scores[a])
    assert action.model_version == 1


def test_bad_frames_stop_without_crashing(policy):
    from navhd_msgs.msg import Action

    nan8 = [math.nan] * 8
    assert answers_to(policy, nan8).reason == Action.REASON_UNKNOWN
    assert answers_to(policy, [1.0] * 5).reason == Action.REASON_MALFORMED
    assert answers_to(policy, [1.0] * 8, layout_version=9).reason == Action.REASON_MALFORMED
    for bad in (nan8, [1.0] * 5):
        assert answers_to(policy, bad).action == Action.STOP
    inf = [math.inf, -math.inf] + [1.0] * 6  # REP 117: far / too close are valid readings
    assert answers_to(policy, inf).reason == Action.REASON_GREEDY
    assert policy.procs[0].alive()
    # trouble is logged once per episode of trouble, not once per frame
    assert policy.procs[0].output.count("fail-safe STOP (unknown)") == 2


def test_stale_input_commands_stop_within_the_timeout(policy):
    import time

    from navhd_msgs.msg import Action

    answers_to(policy, [2.0] * 8)
    t_last = time.monotonic()
    policy.wait_for(
        lambda: any(
            t > t_last and a.reason == Action.REASON_STALE for t, a in policy.timed("action")
        ),
        5,
        "a STALE stop",
        policy.procs,
    )
    t_stop = min(
        t for t, a in policy.timed("action") if t > t_last and a.reason == Action.REASON_STALE
    )
    assert 0.4 < t_stop - t_last < 0.5 + 0.25, t_stop - t_last  # timeout 0.5 s, 0.1 s watchdog
    stale = [a for t, a in policy.timed("action") if t > t_last][0]
    assert stale.action == Action.STOP


def test_model_update_is_hot_swapped_and_bad_ones_refused(policy, untrained_checkpoint):
    from navhd_msgs.msg import ModelUpdate

    data = untrained_checkpoint.read_bytes()

    def update(version, payload, crc=None, fmt=ModelUpdate.FORMAT_CHECKPOINT, expect=None):
        # model_update is latched with depth 1: send the next only once this one was handled
        policy.updates.publish(
            ModelUpdate(
                model_version=version,
                format=fmt,
                data=payload,
                crc32=zlib.crc32(payload) if crc is None else crc,
            )
        )
        policy.wait_for(lambda: expect in policy.procs[0].output, 10, expect, policy.procs)

    crc = zlib.crc32(data)
    update(5, data[:-10], crc=zlib.crc32(data[:-10]),
           expect="v5 (invalid model): checkpoint refused")
    update(6, data, crc=crc ^ 1, expect="v6 (crc mismatch): CRC mismatch")
    update(7, data, fmt=ModelUpdate.FORMAT_FIXED_POINT, expect="v7 (wrong format): format 2")
    update(1, data, expect="v1 (not newer)")
    assert answers_to(policy, [2.0] * 8).model_version == 1
    update(8, data, expect="hot-swapped to model v8")
    assert answers_to(policy, [2.0] * 8).model_version == 8
    assert "truncated payload" in policy.procs[0].output


def test_per_sensor_range_topics_are_synchronized_into_frames(untrained_checkpoint):
    """Robots that publish one sensor_msgs/Range per sonar: a complete set makes one frame."""
    from rosgraph import listener, nodes
    from sensor_msgs.msg import Range
    from waiting import resend_until

    from navhd.layout import default_layout
    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action

    layout = default_layout()
    params = {"model": str(untrained_checkpoint), "input": "ranges", "sync_window": 0.1}
    with nodes(("navhd", "policy_node", params)) as procs, listener() as lst:
        lst.subscribe(Action, ri.ACTION, ri.COMMAND_QOS)
        pubs = {
            s.frame_id: lst.publisher(Range, ri.range_topic(s.frame_id), ri.SENSOR_QOS)
            for s in layout.sensors
        }

        def send_set(values, skip=()):
            stamp = lst.node.get_clock().now().to_msg()
            for s, v in zip(layout.sensors, values, strict=True):
                if s.frame_id in skip:
                    continue
                msg = Range(
                    radiation_type=Range.ULTRASOUND,
                    field_of_view=s.fov,
                    min_range=s.min_range,
                    max_range=s.max_range,
                    range=float(v),
                )
                msg.header.stamp, msg.header.frame_id = stamp, s.frame_id
                pubs[s.frame_id].publish(msg)
            return stamp

        def answered(stamp):
            return [a for a in lst.messages(ri.ACTION) if a.header.stamp == stamp]

        resend_until(
            lambda: send_set([2.0] * 8),
            lambda: any(a.reason == Action.REASON_GREEDY for a in lst.messages(ri.ACTION)),
            30,
            "the node up and matched: an answer",
            procs,
            period=0.2,
        )
        stamp = send_set([1.5] * 8)
        lst.wait_for(lambda: answered(stamp), 5, "the answer to a full set", procs)
        assert answered(stamp)[0].reason == Action.REASON_GREEDY
        n_before = len(lst.messages(ri.ACTION))
        incomplete = send_set([1.0] * 8, skip={layout.sensors[3].frame_id})
        # The node's watchdog says no frame came: a STALE stop after the incomplete set. Had
        # the set made a frame, its answer would be before that STOP on the same topic.
        lst.wait_for(
            lambda: any(a.reason == Action.REASON_STALE
                        for a in lst.messages(ri.ACTION)[n_before:]),
            5,
            "the fail-safe STOP of a node without frames",
            procs,
        )
        assert not answered(incomplete), "a frame was made without sensor 3"
