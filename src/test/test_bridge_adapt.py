"""navhd.bridge.adapt, ROS-free: who may switch on-board learning, and the read-back's checks;
navhd.models.fixed: the read-back as a checkpoint that decides as the firmware does."""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np
import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from navhd.bridge import adapt
from navhd.bridge.chunking import chunk_blob
from navhd.model_gate import NO_TRUSTED_KEYS, UpdateRefused
from navhd.security.signing import (
    BAD_SIGNATURE,
    NOT_NEWER,
    UNKNOWN_KEY,
    UNSIGNED,
    Signer,
    TrustStore,
)
from navhd.wire import AdaptCommand

NOW = 1_800_000_000


def signer(seed: int) -> Signer:
    return Signer(Ed25519PrivateKey.from_private_bytes(bytes([seed]) * 32))


def gate(*signers: Signer) -> adapt.AdaptGate:
    trust = TrustStore([s.private.public_key() for s in signers]) if signers else None
    return adapt.AdaptGate("microbot", trust, clock=lambda: NOW)


def on(**fields) -> AdaptCommand:
    return adapt.command("imitation+reinforce", **fields)


def refused_cause(g: adapt.AdaptGate, req: adapt.Request) -> str:
    with pytest.raises(UpdateRefused) as info:
        g.admit(req)
    return info.value.cause


def test_a_signed_newer_request_passes_and_is_sent_once():
    me = signer(1)
    g, sent = gate(me), []

    def send(c: AdaptCommand) -> bool:
        sent.append(c)
        return True

    g.admit(adapt.sign_request(me, "microbot", on(rate=200), NOW), send)
    assert [c.command for c in sent] == [AdaptCommand.IMITATION | AdaptCommand.REINFORCE]
    assert sent[0].rate == 200 and g.floor == NOW
    g.admit(adapt.sign_request(me, "microbot", adapt.command("rollback"), NOW + 1), send)
    assert sent[-1] == AdaptCommand(command=AdaptCommand.ROLLBACK)


def test_forged_replayed_and_foreign_requests_are_refused_and_counted():
    me, other = signer(1), signer(2)
    g = gate(me)
    good = adapt.sign_request(me, "microbot", on(), NOW)
    g.admit(good)
    cases = {
        NOT_NEWER: good,  # the same request again: a replay
        UNSIGNED: adapt.Request(NOW + 1, on()),
        UNKNOWN_KEY: adapt.sign_request(other, "microbot", on(), NOW + 1),
        # the signature of an OFF on an ON's fields, of a request for another robot
        BAD_SIGNATURE: adapt.Request(NOW + 1, on(), me.key_id, adapt.sign_request(
            me, "microbot", adapt.command("off"), NOW + 1).signature),
        adapt.OUT_OF_WINDOW: adapt.sign_request(me, "microbot", on(), NOW + 10_000),
        adapt.INVALID_COMMAND: adapt.Request(NOW + 1, AdaptCommand(command=7)),
    }
    for cause, req in cases.items():
        assert refused_cause(g, req) == cause
    other_robot = adapt.sign_request(me, "robot2", on(), NOW + 2)
    assert refused_cause(g, other_robot) == BAD_SIGNATURE
    assert g.refused() == {NOT_NEWER: 1, UNSIGNED: 1, UNKNOWN_KEY: 1, BAD_SIGNATURE: 2,
                           adapt.OUT_OF_WINDOW: 1, adapt.INVALID_COMMAND: 1}
    assert g.floor == NOW  # nothing refused moved it


def test_a_model_signature_never_verifies_as_a_command():
    me = signer(1)
    data = adapt.signed_bytes("microbot", on())
    as_model = me.sign(NOW, 2, data)  # FORMAT_FIXED_POINT over the same bytes
    req = adapt.Request(NOW, on(), me.key_id, as_model.signature)
    assert refused_cause(gate(me), req) == BAD_SIGNATURE


def test_a_request_older_than_the_window_is_refused_after_a_restart():
    me = signer(1)
    old = adapt.sign_request(me, "microbot", on(), NOW - adapt.SEQUENCE_WINDOW_S - 1)
    assert refused_cause(gate(me), old) == NOT_NEWER  # a fresh bridge's floor is now - window


def test_without_keys_nothing_passes_and_a_down_link_does_not_use_the_sequence():
    me = signer(1)
    assert refused_cause(gate(), adapt.sign_request(me, "microbot", on(), NOW)) == NO_TRUSTED_KEYS
    g = gate(me)
    req = adapt.sign_request(me, "microbot", adapt.command("off"), NOW)
    with pytest.raises(UpdateRefused) as info:
        g.admit(req, lambda _c: False)
    assert info.value.cause == adapt.LINK_DOWN
    g.admit(req, lambda _c: True)  # the same request once the link is back


def test_request_fields_carry_no_answer_and_off_no_parameters():
    cmd = AdaptCommand(command=AdaptCommand.OFF, rate=9, updates=5, rolled_back=1)
    assert adapt.request_fields(cmd) == AdaptCommand(command=AdaptCommand.OFF)
    with pytest.raises(UpdateRefused, match="max_step"):
        adapt.check_command(AdaptCommand(command=AdaptCommand.REINFORCE, max_step=9))
    with pytest.raises(ValueError, match="unknown adapt command"):
        adapt.command("faster")
    assert adapt.next_sequence(0, lambda: NOW + 0.7) == NOW
    assert adapt.next_sequence(NOW + 5, lambda: NOW) == NOW + 6


@pytest.fixture(scope="module")
def blob() -> bytes:
    """The shipped model's blob (the one linked into the firmware)."""
    return (Path(__file__).resolve().parents[2] / "firmware" / "models"
            / "navhd_model.bin").read_bytes()


def test_read_back_assembles_in_order_and_checks_the_blob(blob):
    rb = adapt.ReadBack(num_sensors=8)
    chunks = chunk_blob(1, blob)
    got = [rb.feed(c) for c in chunks]
    assert got[:-1] == [None] * (len(chunks) - 1) and got[-1].blob == blob
    with pytest.raises(adapt.ReadBackError, match="not 0"):
        adapt.ReadBack().feed(chunks[1])
    rb = adapt.ReadBack()
    rb.feed(chunks[0])
    with pytest.raises(adapt.ReadBackError, match="expected"):
        rb.feed(chunks[2])
    rb = adapt.ReadBack()
    rb.feed(chunks[0])
    with pytest.raises(adapt.ReadBackError, match="another transfer"):
        rb.feed(chunk_blob(2, blob)[1])
    bad = bytearray(blob)
    bad[100] ^= 1
    rb = adapt.ReadBack()
    with pytest.raises(adapt.ReadBackError, match="CRC"):
        for c in chunk_blob(1, bytes(bad)):
            c.crc32 = zlib.crc32(blob)
            rb.feed(c)
    rb = adapt.ReadBack(num_sensors=6)
    with pytest.raises(adapt.ReadBackError, match="sensors"):
        for c in chunks:
            rb.feed(c)


def test_a_huge_read_back_is_refused_before_any_buffer(blob):
    first = chunk_blob(1, blob)[0]
    first.total_size = 2**31
    rb = adapt.ReadBack()
    with pytest.raises(adapt.ReadBackError, match="1..8192"):
        rb.feed(first)
    assert rb.received == 0


def test_the_fixed_checkpoint_decides_as_the_firmware_reference(blob, tmp_path):
    import torch

    from navhd.checkpoint import load_checkpoint, save_checkpoint
    from navhd.export import adapt as ref
    from navhd.export.fixed_point import decide, from_blob, observe_q15, ranges_to_mm
    from navhd.layout import default_layout
    from navhd.models.fixed import NavHDFixed
    from navhd.policy import Policy

    rng = np.random.default_rng(16)
    model = from_blob(blob)
    learner = ref.Learner(model, ref.REINFORCE, 200, 8, 300, -32000)
    for t in range(30):
        r = rng.uniform(0.2, 4.0, 8).round(3)
        r[rng.integers(8)] = 0.1 if t % 3 == 2 else r[0]
        learner.decide((t, 0), observe_q15(r, model))
        learner.observe(ref.nearest_mm(ranges_to_mm(r)))
    assert learner.updates > 3
    adapted = from_blob(ref.adapted_blob(blob, learner.c_q, learner.k_q))
    net = NavHDFixed.from_fixed(adapted)
    save_checkpoint(tmp_path / "model.pt", model_name="navhd-fixed", hyper=net.hyper,
                    layout=default_layout(), model=net, extra={"model_version": 1})
    policy = Policy.from_checkpoint(load_checkpoint(tmp_path / "model.pt", expect_d=8))
    probes = rng.uniform(0.05, 7.0, (200, 8)).round(3)
    obs = np.clip(probes / (adapted.max_range_mm / 1000), 0, 1).astype(np.float32)
    actions, _ = policy.act(obs)
    assert actions.tolist() == [decide(adapted, p.tolist())[0] for p in probes]
    assert net.to_fixed(1).c_q.tolist() == adapted.c_q.tolist()
    assert NavHDFixed().forward(torch.zeros(1, 8)).dtype == torch.float64


def test_a_label_gets_the_firmwares_own_stamp_of_the_decision():
    from navhd.bridge import StampMap
    from navhd.wire import Stamp

    stamps = StampMap(depth=2)
    stamps.restamp(Stamp(5, 0), Stamp(1700, 1))  # a mirrored frame, restamped with host time
    assert stamps.firmware(Stamp(1700, 1)) == Stamp(5, 0)
    assert stamps.firmware(Stamp(42, 0)) == Stamp(42, 0)  # a host-sent frame's own stamp
    assert stamps.firmware(Stamp(0, 0)) == Stamp(0, 0)  # the latest decision
