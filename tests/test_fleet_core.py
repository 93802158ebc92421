"""The fleet's transport pieces without processes: keys, CDR, the inbox's counters, the actor's
model gate and stream numbering (real simulator, real checkpoints, real signatures)."""

from __future__ import annotations

import time
import zlib

import numpy as np
import pytest
from waiting import wait_for

from navhd.fleet import keys
from navhd.fleet.codec import (
    CodecError,
    Received,
    decode_model_update,
    decode_transition,
    encode_model_update,
    encode_transitions,
    to_arrays,
)
from navhd.fleet.inbox import TransitionInbox
from navhd.learn.data import TransitionArrays
from navhd.model_gate import ModelGate, UpdateRefused
from navhd.security.signing import Signer, TrustStore, generate_keypair


def _batch(n: int, width: int = 8, seed: int = 0) -> TransitionArrays:
    rng = np.random.default_rng(seed)
    return TransitionArrays(
        rng.random((n, width), dtype=np.float32), rng.integers(0, 4, n),
        rng.standard_normal(n).astype(np.float32), rng.random((n, width), dtype=np.float32),
        rng.random(n) < 0.2, np.zeros(n, bool))


def _row(env: int, episode: int, step: int, done: bool = False, inc: str = "i1") -> Received:
    z = np.zeros(8, np.float32)
    return Received(inc, env, episode, step, z, 0, 0.0, z, done, False)




def test_actor_names_are_one_key_chunk_and_not_the_learners():
    assert keys.transition_key("a-1.x_2") == "navhd/a-1.x_2/transition"
    for bad in ("", "a/b", "a*", "**", "fleet", "a b"):
        with pytest.raises(ValueError):
            keys.transition_key(bad)
    assert keys.actor_of("navhd/a3/transition") == "a3"
    with pytest.raises(ValueError):
        keys.actor_of("other/a3/transition")


def test_transitions_round_trip_and_read_as_rclpy_reads_them():
    batch = _batch(5)
    payloads = encode_transitions(batch, np.array([0, 1, 2, 3, 4]), np.array([7] * 5),
                                  np.arange(5), "inc9", 1_700_000_000_123_456_789)
    rows = [decode_transition(p) for p in payloads]
    back, wrong = to_arrays(rows, 8)
    assert wrong == 0
    for a, b in zip(back, batch, strict=True):
        np.testing.assert_array_equal(a, np.asarray(b, a.dtype))
    assert [(r.incarnation, r.env, r.episode, r.step) for r in rows][3] == ("inc9", 3, 7, 3)
    # The same bytes are a navhd_msgs/Transition to ROS (rclpy's own deserializer).
    from rclpy.serialization import deserialize_message

    from navhd_msgs.msg import Transition

    msg = deserialize_message(payloads[2], Transition)
    assert msg.header.frame_id == "inc9/env2" and msg.step == 2 and msg.episode == 7
    np.testing.assert_array_equal(np.asarray(msg.state, np.float32), batch.obs[2])
    assert msg.header.stamp.nanosec == 123_456_789


def test_garbage_and_foreign_transitions_are_codec_errors():
    with pytest.raises(CodecError):
        decode_transition(b"\x00\x01garbage")
    foreign = encode_transitions(_batch(1), np.array([0]), np.array([0]), np.array([0]),
                                 "x", 0)[0].replace(b"x/env0", b"nostrm")
    with pytest.raises(CodecError, match="frame_id"):
        decode_transition(foreign)
    with pytest.raises(ValueError, match="Transition holds"):
        encode_transitions(_batch(1, width=129), np.array([0]), np.array([0]), np.array([0]),
                           "x", 0)
    _, wrong = to_arrays([_row(0, 0, 0)], width=4)
    assert wrong == 1


def test_signed_model_update_passes_the_gate_and_unsigned_or_stale_do_not(tmp_path):
    key, pub = generate_keypair(tmp_path)
    signer = Signer.from_file(key)
    data = b"checkpoint bytes"
    sig = signer.sign(3, 1, data)
    gate = ModelGate(1, TrustStore.from_files([str(pub)]), False, running_version=0)
    update = decode_model_update(encode_model_update(3, data, 5, sig.key_id, sig.signature), "t")
    assert update.crc32 == zlib.crc32(data) and update.data == data
    gate.admit(update)
    gate.accept(3)
    for payload, cause in ((encode_model_update(9, data, 5), "unsigned"),
                           (encode_model_update(3, data, 5, sig.key_id, sig.signature),
                            "not newer")):
        with pytest.raises(UpdateRefused) as refused:
            gate.admit(decode_model_update(payload, "t"))
        assert refused.value.cause == cause
    assert gate.refused == {"unsigned": 1, "not newer": 1}


def test_inbox_is_bounded_drop_oldest_and_counts_it():
    inbox = TransitionInbox(capacity=3)
    for step in range(5):
        inbox.put("a", _row(0, 0, step))
    assert inbox.overflow == 2 and inbox.received == 5
    assert [r.step for r in inbox.drain()] == [2, 3, 4]
    assert len(inbox) == 0 and inbox.drain() == []


def test_inbox_counts_gaps_per_stream_rejoins_and_reordering():
    inbox = TransitionInbox()
    for env, ep, st, done in ((0, 0, 0, False), (0, 0, 1, False), (1, 0, 0, False),
                              (0, 0, 4, True),   # steps 2, 3 lost
                              (0, 1, 0, False),  # after an end: nothing lost
                              (1, 2, 1, False),  # env1: rest of ep 0, ep 1, step 0 of ep 2
                              (1, 2, 1, False)):  # a duplicate goes backwards
        inbox.put("a", _row(env, ep, st, done))
    counts = inbox.actors["a"]
    assert counts.lost == 2 + 3 and counts.out_of_order == 1 and counts.rejoins == 0
    inbox.put("a", _row(0, 0, 0, inc="i2"))  # the actor came back: a new stream, not a gap
    assert counts.rejoins == 1 and counts.lost == 5
    inbox.on_sample("navhd/a/transition", b"junk")
    inbox.on_sample("nonsense", b"junk")
    assert inbox.undecodable == 2
    snap = inbox.snapshot()
    assert snap["actors"]["a"]["received"] == 8 and snap["lost"] == 5


@pytest.fixture(scope="module")
def learner_versions(tmp_path_factory):
    """Two real checkpoints of an OnlineLearner (v1, v2), signed, and the key files."""
    from navhd.learn.dqn import DQNConfig
    from navhd.learn.online import OnlineConfig, OnlineLearner

    folder = tmp_path_factory.mktemp("fleet")
    key, pub = generate_keypair(folder / "keys")
    learner = OnlineLearner(folder / "run", hyper={"d": 8}, dqn=DQNConfig(learning_starts=64),
                            online=OnlineConfig(publish_every=5, learning_starts=64), seed=0)
    learner.add(_batch(128))
    versions = []
    for _ in range(2):
        while not learner.step(50):
            pass
        versions.append(learner.new_version())
    return versions, Signer.from_file(key), pub


def _signed_payload(signer: Signer, version: int, data: bytes) -> bytes:
    sig = signer.sign(version, 1, data)
    return encode_model_update(version, data, time.time_ns(), sig.key_id, sig.signature)


def test_actor_numbers_its_streams_so_a_perfect_link_shows_no_loss(learner_versions):
    from navhd_bringup.fleet.actor import Actor, ActorSettings

    (_, _), signer, pub = learner_versions
    inbox = TransitionInbox()
    actor = None

    def emit(batch, envs, episodes, steps):
        for p in encode_transitions(batch, envs, episodes, steps, actor.incarnation, 0):
            inbox.on_sample("navhd/a0/transition", p)

    actor = Actor(ActorSettings("a0", num_envs=4, seed=1, trusted_keys=(str(pub),)), emit)
    try:
        while actor.episodes < 6:  # several episode ends and autoresets per env
            actor.step()
    finally:
        actor.stop()
    a = inbox.actors["a0"]
    assert a.received == actor.transitions > 0
    assert a.lost == 0 and a.out_of_order == 0 and inbox.undecodable == 0
    assert actor.snapshot()["model_version"] == 0 and actor.epsilon() == 1.0  # no model yet


def test_actor_hot_swaps_signed_updates_and_counts_refusals(learner_versions):
    from navhd_bringup.fleet.actor import Actor, ActorSettings

    (v1, v2), signer, pub = learner_versions
    actor = Actor(ActorSettings("a0", num_envs=2, seed=2, eps_start=0.5,
                                trusted_keys=(str(pub),)), lambda *a: None)
    try:
        assert actor.epsilon() == 1.0  # no model: all random
        actor.offer_update(_signed_payload(signer, *v2), "test")
        wait_for(lambda: actor.model_version == 2, 30, "signed v2 to load")
        sig = signer.sign(50, 1, v2[1])
        forged = encode_model_update(50, v2[1] + b"x", 0, sig.key_id, sig.signature)
        for payload, cause in ((encode_model_update(99, v2[1], 0), "unsigned"),
                               (_signed_payload(signer, *v1), "not newer"),  # a replay
                               (forged, "bad signature")):  # bytes changed after signing
            actor.offer_update(payload, cause)
            wait_for(lambda c=cause: actor.gate.refused[c] == 1, 30, f"refusal: {cause}")
        actor.offer_update(b"not cdr", "junk")
        assert actor.undecodable_updates == 1
        assert actor.model_version == 2 and actor.gate.accepted == 1
        assert actor.epsilon() == 0.5  # the model acts, with the schedule's exploration
        actor.step()
    finally:
        actor.stop()


def test_actor_without_keys_refuses_every_update(learner_versions):
    from navhd_bringup.fleet.actor import Actor, ActorSettings

    (v1, _), signer, _ = learner_versions
    actor = Actor(ActorSettings("a0", num_envs=1, seed=3), lambda *a: None)
    try:
        actor.offer_update(_signed_payload(signer, *v1), "test")
        wait_for(lambda: actor.gate.refused["no trusted keys"] == 1, 30, "the refusal")
        assert actor.model_version == 0
    finally:
        actor.stop()


@pytest.mark.parametrize("name,mode", [("fleet_router", "router"), ("fleet_client", "client")])
def test_shipped_fleet_zenoh_configs_load_and_stay_on_loopback(name, mode):
    import json
    from pathlib import Path

    from navhd.bridge.zenoh_mirror import config_from_file

    conf = config_from_file(Path(__file__).parents[1] / "bringup" / "zenoh" / f"{name}.json5")
    assert json.loads(conf.get_json("mode")) == mode
    endpoints = json.loads(conf.get_json("listen/endpoints" if mode == "router"
                                         else "connect/endpoints"))
    assert endpoints == ["tcp/127.0.0.1:7447"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
