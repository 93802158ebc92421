"""ModelUploader over a real pty (the stand-in firmware of test_bridge_peer.py): the desired model,
the newest one sent last, a refusal that must not drop a newer model, a firmware that comes back
without its model. Transfers are held at their first chunk with events, never timed."""

from __future__ import annotations

import threading
import zlib

import pytest
from test_bridge import make_blob
from test_bridge_peer import FakeFirmware, PtyPort

from navhd.bridge import (
    BridgeLink,
    LinkConfig,
    LinkEvents,
    LinkState,
    ModelUploader,
    Submitted,
    UpdateRefused,
)
from navhd.wire import Hello, ModelChunk

WAIT = 10.0  # s; every wait below ends on a condition long before this


class Rig:
    """A FakeFirmware on a pty, a BridgeLink to it, and a ModelUploader on that link, wired as
    bridge_node wires them (Hellos report the firmware's model, a relink re-queues)."""

    def __init__(self, folder, attempts: int = 1) -> None:
        self.port = PtyPort(folder)
        self.fw = FakeFirmware(self.port)
        self.results: list[tuple[int, object]] = []
        self.link = BridgeLink(
            LinkConfig(
                self.port.url,
                expected_sensors=8,
                silence_timeout=10.0,  # the stand-in sends nothing unasked: no silence drops
                handshake_timeout=0.5,
                reconnect_min=0.05,
                reconnect_max=0.2,
                chunk_gap=0.0,
                answer_timeout=5.0,
            ),
            LinkEvents(
                on_up=lambda hello: self.uploader.on_link_up(hello),
                on_hello=lambda hello: self.uploader.note_firmware_model(hello.model_version),
            ),
        )
        self.uploader = ModelUploader(
            self.link,
            attempts=attempts,
            on_result=lambda checked, result: self.results.append((checked.version, result)),
        )
        self.uploader.start()
        self.link.start()
        assert self.link.wait_up(WAIT)

    def submit(self, version: int, seed: int = 0, d: int = 8) -> Submitted:
        blob = make_blob(version, d=d, seed=seed)
        return self.uploader.submit(version, blob, zlib.crc32(blob))[1]

    def hold_first_chunk_of(self, version: int) -> tuple[threading.Event, threading.Event]:
        """(held, release): the firmware stops at the first chunk of `version` until released,
        so that transfer is certainly in flight and unanswered while the test acts."""
        held, release = threading.Event(), threading.Event()

        def hold(chunk: ModelChunk) -> None:
            if chunk.model_version == version and chunk.offset == 0 and not held.is_set():
                held.set()
                assert release.wait(WAIT)

        self.fw.on_chunk = hold
        return held, release

    def wait(self, predicate, what: str) -> None:
        assert self.uploader.wait_for(predicate, WAIT), f"{what}: {self.uploader.state()}"

    def close(self) -> None:
        self.uploader.close()
        self.link.close()
        self.fw.close()
        self.port.unplug()


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    yield r
    r.close()


def idle(transfers: int):
    return lambda s: s.transfers == transfers and not s.due and s.in_flight is None


def test_a_model_submitted_during_a_transfer_is_sent_right_after_it(rig):
    held, release = rig.hold_first_chunk_of(5)
    assert rig.submit(5) is Submitted.SENDING
    assert held.wait(WAIT)
    state = rig.uploader.state()
    assert state.in_flight.version == 5 and state.transfers == 0
    assert rig.submit(6, seed=1) is Submitted.SENDING
    state = rig.uploader.state()
    assert state.desired.version == 6 and state.due and state.in_flight.version == 5
    release.set()
    rig.wait(idle(2), "both transfers")
    assert [(v, r.ok) for v, r in rig.results] == [(5, True), (6, True)]
    assert rig.fw.model_version == 6 and rig.uploader.state().desired.version == 6
    versions = [c.model_version for c in rig.fw.chunks]
    assert versions == sorted(versions) and set(versions) == {5, 6}  # v6 strictly after v5
    assert rig.uploader.state().attempts == 2 == rig.link.stats.upload_attempts


def test_a_refusal_does_not_drop_a_newer_model_submitted_during_it(rig):
    """The check-then-clear race: v5 is refused while v6 waits; v6 must stay desired and go."""
    rig.fw.refuse_versions = {5}
    held, release = rig.hold_first_chunk_of(5)
    rig.submit(5)
    assert held.wait(WAIT)
    rig.submit(6, seed=1)
    release.set()
    rig.wait(idle(2), "the refused transfer and the next")
    (v5, refused), (v6, sent) = rig.results
    assert (v5, v6) == (5, 6) and refused.refused and sent.ok, rig.results
    assert rig.fw.model_version == 6 and rig.uploader.state().desired.version == 6


def test_a_refused_model_is_no_longer_desired_and_not_resent_on_relink(rig):
    rig.fw.refuse_versions = {5}
    rig.submit(5)
    rig.wait(idle(1), "the refused transfer")
    assert rig.results[0][1].refused and rig.uploader.state().desired is None
    reconnects = rig.link.stats.connects
    rig.port.unplug()
    assert rig.link.wait_for(lambda: rig.link.state is not LinkState.UP, WAIT)
    rig.port.replug()
    assert rig.link.wait_for(lambda: rig.link.stats.connects > reconnects, WAIT)
    assert rig.uploader.state().transfers == 1 and rig.fw.model_version == 1


def test_a_firmware_that_comes_back_without_the_model_gets_it_again(rig):
    rig.submit(5)
    rig.wait(idle(1), "the first transfer")
    assert rig.fw.model_version == 5 and rig.uploader.firmware_model == 5
    rig.port.unplug()
    assert rig.link.wait_for(lambda: rig.link.state is not LinkState.UP, WAIT)
    rig.fw.model_version = 1  # it rebooted: a model sent over the link is gone
    rig.port.replug()
    rig.wait(idle(2), "the transfer after the relink")
    assert [(v, r.ok) for v, r in rig.results] == [(5, True), (5, True)]
    assert rig.fw.model_version == 5 and rig.uploader.firmware_model == 5
    # the model it runs: kept as desired, nothing sent
    assert rig.submit(5) is Submitted.RUNNING
    assert rig.uploader.state().desired.version == 5 and not rig.uploader.state().due


def test_a_relink_during_the_transfer_of_the_same_model_sends_it_once(rig):
    held, release = rig.hold_first_chunk_of(5)
    rig.submit(5)
    assert held.wait(WAIT)
    hello = Hello(protocol_version=Hello.PROTOCOL_VERSION, model_version=1, num_sensors=8,
                  num_actions=4)
    assert rig.uploader.on_link_up(hello).version == 5  # queued again...
    release.set()
    rig.wait(idle(1), "the transfer, then the skipped duplicate")
    assert len(rig.results) == 1 and rig.fw.model_version == 5  # ...and found running


def test_submit_refuses_what_the_firmware_would_refuse_and_keeps_the_desired_model(rig):
    rig.submit(5)
    rig.wait(idle(1), "the first transfer")
    blob = make_blob(6)
    with pytest.raises(UpdateRefused, match="CRC"):
        rig.uploader.submit(6, blob, zlib.crc32(blob) ^ 1)
    with pytest.raises(UpdateRefused, match="takes 16 sensors"):
        rig.submit(7, d=16)
    state = rig.uploader.state()
    assert state.desired.version == 5 and not state.due and state.transfers == 1


def test_attempts_must_be_positive(rig):
    with pytest.raises(ValueError, match="attempts"):
        ModelUploader(rig.link, attempts=0)
