"""Attacks on policy_node from the DDS graph (issue 10), each against the real node process.

Where an attack worked before, the test first shows it working with the development switch
(`allow_unsigned_models`, what every policy_node did before signatures), then refused with
trusted keys, with the node still answering with its own model.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import zlib

import pytest
import torch

pytestmark = [pytest.mark.ros, pytest.mark.slow]

MAX_U32 = 4294967295


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    from navhd.security.signing import Signer, generate_keypair

    folder = tmp_path_factory.mktemp("keys")
    owner_key, owner_pub = generate_keypair(folder / "owner")
    rogue_key, _ = generate_keypair(folder / "rogue")
    return Signer.from_file(owner_key), owner_pub, Signer.from_file(rogue_key)


@pytest.fixture
def signed_model(untrained_checkpoint, keys, tmp_path):
    from navhd.security.signing import write_signature
    from navhd_msgs.msg import ModelUpdate

    path = tmp_path / "model.pt"
    shutil.copyfile(untrained_checkpoint, path)
    write_signature(path, keys[0], 1, ModelUpdate.FORMAT_CHECKPOINT)
    return path


def start_policy(params, env=None):
    """A policy_node, a listener with action / frames / updates / layout endpoints, answering."""
    import contextlib

    from rosgraph import listener, nodes
    from test_policy_node import wait_until_answering

    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action, ModelUpdate, RangeArray, SensorLayout

    @contextlib.contextmanager
    def running():
        with nodes(("navhd", "policy_node", {"timeout": 0.5, **params})) as procs, \
                listener() as lst:
            lst.subscribe(Action, ri.ACTION, ri.COMMAND_QOS)
            lst.frames = lst.publisher(RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS)
            lst.updates = lst.publisher(ModelUpdate, ri.MODEL_UPDATE, ri.LATCHED_QOS)
            lst.layouts = lst.publisher(SensorLayout, ri.SENSOR_LAYOUT, ri.LATCHED_QOS)
            lst.procs = procs
            wait_until_answering(lst, procs, 60)
            yield lst
    return running()


def update_msg(data: bytes, version: int, signer=None):
    from navhd_msgs.msg import ModelUpdate

    fmt = ModelUpdate.FORMAT_CHECKPOINT
    msg = ModelUpdate(model_version=version, format=fmt, data=data, crc32=zlib.crc32(data))
    if signer is not None:
        sig = signer.sign(version, fmt, data)
        msg.key_id, msg.signature = sig.key_id, list(sig.signature)
    return msg


def send_update(lst, msg, expect: str, timeout: float = 20) -> None:
    """Publish one (latched, depth 1) update and wait for the node's line about it."""
    lst.updates.publish(msg)
    lst.wait_for(lambda: expect in lst.procs[0].output, timeout, expect, lst.procs)


def other_model_bytes(seed: int) -> bytes:
    from navhd.checkpoint import checkpoint_to_bytes
    from navhd.layout import default_layout
    from navhd.models import build

    torch.manual_seed(seed)
    model = build("navhd", d=8)
    return checkpoint_to_bytes(model_name="navhd", hyper=model.hyper, layout=default_layout(),
                               model=model)


def test_a_rogue_update_took_over_before_and_is_refused_with_trusted_keys(
        untrained_checkpoint, signed_model, keys):
    from test_policy_node import answers_to

    owner, owner_pub, rogue = keys
    rogue_data = other_model_bytes(7)
    # before: anyone's update with a valid CRC and the largest version drives the robot
    with start_policy({"model": str(untrained_checkpoint), "allow_unsigned_models": True}) as lst:
        send_update(lst, update_msg(rogue_data, MAX_U32), f"hot-swapped to model v{MAX_U32}")
        assert answers_to(lst, [2.0] * 8).model_version == MAX_U32
    # now: unsigned and rogue-signed are refused, the owner's next version still goes in
    with start_policy({"model": str(signed_model), "trusted_keys": [str(owner_pub)]}) as lst:
        send_update(lst, update_msg(rogue_data, MAX_U32), f"v{MAX_U32} (unsigned)")
        send_update(lst, update_msg(rogue_data, MAX_U32, rogue), f"v{MAX_U32} (unknown key)")
        forged = update_msg(rogue_data, MAX_U32, owner)
        forged.data = list(other_model_bytes(8))  # the owner's signature, other bytes
        forged.crc32 = zlib.crc32(bytes(forged.data))
        send_update(lst, forged, f"v{MAX_U32} (bad signature)")
        assert answers_to(lst, [2.0] * 8).model_version == 1
        genuine = update_msg(other_model_bytes(9), 2, owner)
        send_update(lst, genuine, "hot-swapped to model v2")
        assert answers_to(lst, [2.0] * 8).model_version == 2
        send_update(lst, update_msg(untrained_checkpoint.read_bytes(), 1, owner),
                    "v1 (not newer)")  # an older signed model cannot be put back
        assert answers_to(lst, [2.0] * 8).model_version == 2
        assert lst.procs[0].alive()


def _hostile_checkpoints() -> dict[str, bytes]:
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "test"))
    from test_checkpoint_validation import _good_payload, _tamper, _wrap

    lists = _good_payload()
    lists["state_dict"] = {k: v.tolist() for k, v in lists["state_dict"].items()}
    return {"extra hyper key": _wrap(_tamper(hyper__bogus=1)),
            "lists instead of tensors": _wrap(lists),
            "k = 7": _wrap(_tamper(hyper__k=7)),
            "n = 20,000,000 in 2 KB": _wrap(_tamper(hyper__n=20_000_000))}


def test_malformed_and_oversized_updates_leave_the_node_running_with_its_model(
        signed_model, keys):
    from test_policy_node import answers_to

    owner, owner_pub, _ = keys
    with start_policy({"model": str(signed_model), "trusted_keys": [str(owner_pub)]}) as lst:
        for version, (name, data) in enumerate(_hostile_checkpoints().items(), start=10):
            # signed by the owner: the checkpoint checks are the last line, not the signature
            send_update(lst, update_msg(data, version, owner), "(invalid model)")
            assert lst.procs[0].alive(), name
            assert answers_to(lst, [2.0] * 8).model_version == 1, name
        assert lst.procs[0].output.count("(invalid model)") == 1  # logged once per cause


def test_the_fail_safe_keeps_its_rate_during_a_2_s_model_load(signed_model, keys, monkeypatch):
    from test_policy_node import answers_to
    from waiting import wait_for

    from navhd_msgs.msg import Action

    owner, owner_pub, _ = keys
    monkeypatch.setenv("NAVHD_POLICY_LOAD_DELAY_S", "2.0")
    with start_policy({"model": str(signed_model), "trusted_keys": [str(owner_pub)]}) as lst:
        answers_to(lst, [2.0] * 8)
        lst.updates.publish(update_msg(other_model_bytes(3), 5, owner))
        # no more frames: the watchdog must say STOP (STALE) every 0.1 s throughout the load
        wait_for(lambda: "hot-swapped to model v5" in lst.procs[0].output, 30,
                 "the slow load to finish", lst.procs)
        stale = [t for t, a in lst.timed("action") if a.reason == Action.REASON_STALE]
        assert len(stale) >= 15, len(stale)  # >= 1.5 s of 10 Hz heartbeats inside the load
        gaps = [b - a for a, b in zip(stale, stale[1:], strict=False)]
        # A load that held the executor would leave a gap of the whole 2 s delay. Below that,
        # it is the machine's scheduling: under 0.35 s (this test's old bound) in the runs before,
        # 0.71 s in a fresh-clone run with a busy loop on the other core (2026-12-16).
        assert max(gaps) < 1.0, max(gaps)


def test_a_spoofed_layout_does_not_stop_the_robot(signed_model, keys):
    from test_policy_node import answers_to

    from navhd.layout import ring_layout
    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action

    _, owner_pub, _ = keys
    with start_policy({"model": str(signed_model), "trusted_keys": [str(owner_pub)]}) as lst:
        spoof = ri.layout_to_msg(dataclasses.replace(ring_layout(8), version=99),
                                 lst.node.get_clock().now().to_msg(), "base_link")
        lst.layouts.publish(spoof)
        lst.wait_for(lambda: "disagrees with the model's layout" in lst.procs[0].output, 20,
                     "the spoofed layout reported", lst.procs)
        answer = answers_to(lst, [2.0] * 8, layout_version=1)
        assert answer.reason == Action.REASON_GREEDY  # genuine frames still drive


@pytest.mark.parametrize("offset_s", [-1.8e9, 86400.0, 2.0**31 - 1.8e9], ids=["1970", "tomorrow",
                                                                            "2038"])
def test_frames_stamped_far_from_the_clock_are_stale(signed_model, keys, offset_s):
    from navhd_msgs.msg import Action, RangeArray

    _, owner_pub, _ = keys
    with start_policy({"model": str(signed_model), "trusted_keys": [str(owner_pub)]}) as lst:
        frame = RangeArray(layout_version=1, ranges=[2.0] * 8)
        now = lst.node.get_clock().now().nanoseconds * 1e-9
        t = max(0.0, now + offset_s)
        frame.header.stamp.sec, frame.header.stamp.nanosec = int(t), 0
        seen = len(lst.messages("action"))
        lst.frames.publish(frame)
        lst.wait_for(lambda: "from this node's clock" in lst.procs[0].output, 20,
                     "the bad stamp reported", lst.procs)
        answers = lst.messages("action")[seen:]
        assert answers and all(a.action == Action.STOP for a in answers)
        assert not any(a.reason == Action.REASON_GREEDY and a.header.stamp.sec == int(t)
                       for a in answers)


def test_one_set_of_ranges_stamped_2_to_the_31_does_not_silence_later_frames(signed_model, keys):
    from rosgraph import listener, nodes
    from sensor_msgs.msg import Range
    from waiting import resend_until, wait_for

    from navhd.layout import default_layout
    from navhd.ros import interface as ri
    from navhd_msgs.msg import Action

    _, owner_pub, _ = keys
    layout = default_layout()
    params = {"model": str(signed_model), "trusted_keys": [str(owner_pub)], "input": "ranges",
              "sync_window": 0.1}
    with nodes(("navhd", "policy_node", params)) as procs, listener() as lst:
        lst.subscribe(Action, ri.ACTION, ri.COMMAND_QOS)
        pubs = {f: lst.publisher(Range, ri.range_topic(f), ri.SENSOR_QOS)
                for f in layout.frame_ids}

        def send_set(sec: int | None = None) -> None:
            stamp = lst.node.get_clock().now().to_msg()
            if sec is not None:
                stamp.sec, stamp.nanosec = sec, 0
            for f, pub in pubs.items():
                pub.publish(Range(header=_header(stamp, f), range=2.0, min_range=0.15,
                                  max_range=6.45))

        # Phases, each its own wait: policy_node's start (torch: slow on a loaded machine),
        # then every sensor topic matched, then the poisoned set reported.
        wait_for(lambda: "model navhd v1" in procs[0].output, 120, "policy_node up", procs)
        wait_for(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 60,
                 "policy_node subscribed to every range topic", procs)
        resend_until(lambda: send_set(2**31 - 1), lambda: "from this node's clock" in
                     procs[0].output, 30, "the poisoned set reported", procs)
        resend_until(send_set, lambda: any(a.reason == Action.REASON_GREEDY
                                           for a in lst.messages("action")),
                     30, "a genuine frame answered after the poisoned set", procs)
        assert math.isfinite(lst.messages("action")[-1].scores[0])


def _header(stamp, frame_id):
    from std_msgs.msg import Header

    return Header(stamp=stamp, frame_id=frame_id)
