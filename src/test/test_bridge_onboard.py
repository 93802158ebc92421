"""OnboardLearning over a real pty: the stand-in firmware of test_bridge_peer.py, taught here to
answer AdaptCommands as firmware/src/app.c (on_adapt) does. Requests gated and answered in order,
the firmware's own rollback, the read-back (whole, busy, timed out, ended by close), labels only
while learning from them, and the answers' pairing under concurrent requests. Every wait ends on
a condition; the one timeout that is waited out is the read-back's own, made short here."""

from __future__ import annotations

import logging
import threading

import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from test_bridge import make_blob
from test_bridge_peer import FakeFirmware, PtyPort

from navhd.bridge import BridgeLink, LinkConfig, LinkEvents, OnboardLearning, OnboardReply, adapt
from navhd.bridge.chunking import chunk_blob
from navhd.security.signing import NOT_NEWER, UNSIGNED, Signer, TrustStore
from navhd.wire import Action, AdaptCommand, Stamp

WAIT = 10.0  # s; every wait below ends on a condition long before this
NOW = 1_800_000_000  # the gate's clock: sequences within 300 s of it
ROBOT = "microbot"
LOGGER = "navhd.bridge.onboard"  # OnboardLearning's default log


class LearningFirmware(FakeFirmware):
    """A FakeFirmware that answers every AdaptCommand with the mode it then runs (app.c's
    on_adapt), then, for READ, sends its model as ModelChunks. Its answer's `rate` echoes the
    command's, so a test can tell answers apart. Each frame it takes is signalled on `got`."""

    def __init__(self, port: PtyPort, blob: bytes) -> None:
        self.blob = blob
        self.mode = AdaptCommand.OFF
        self.read_chunks = True  # False: READ is answered, its chunks never come
        self.hold_read: threading.Event | None = None  # READ's chunks wait until it is set
        self.got = threading.Condition()
        super().__init__(port)  # starts the reader thread: the attributes above first

    def _answer(self, frame) -> None:
        with self.got:
            self.got.notify_all()
        f = frame.fields
        if not isinstance(f, AdaptCommand):
            super()._answer(frame)
            return
        if f.command in adapt.ON_MODES:
            self.mode = f.command
        elif f.command in adapt.STOPPING:
            self.mode = AdaptCommand.OFF
        self.send(AdaptCommand(command=self.mode, rate=f.rate, frames=len(self.received)))
        if f.command == AdaptCommand.READ and self.read_chunks:
            if self.hold_read is not None:
                assert self.hold_read.wait(WAIT)
            for chunk in chunk_blob(self.model_version, self.blob):
                self.send(chunk)

    def wait(self, predicate, what: str) -> None:
        with self.got:
            assert self.got.wait_for(predicate, WAIT), what


class Rig:
    """LearningFirmware on a pty, a BridgeLink to it, an OnboardLearning on that link, wired as
    bridge_node wires them (link-up re-arms; answers and chunks from the link's thread)."""

    def __init__(self, folder, start: AdaptCommand | None = None,
                 read_timeout: float = WAIT) -> None:
        self.port = PtyPort(folder)
        self.blob = make_blob(1)  # the stand-in runs model v1
        self.fw = LearningFirmware(self.port, self.blob)
        self.me = Signer(Ed25519PrivateKey.from_private_bytes(bytes([1]) * 32))
        self.gate = adapt.AdaptGate(ROBOT, TrustStore([self.me.private.public_key()]),
                                    clock=lambda: NOW)
        self.replies: list[OnboardReply] = []
        self.replied = threading.Condition()
        self.link = BridgeLink(
            LinkConfig(self.port.url, expected_sensors=8, silence_timeout=10.0,
                       handshake_timeout=0.5, reconnect_min=0.05, reconnect_max=0.2),
            LinkEvents(
                on_up=lambda hello: self.onboard.rearm(),
                on_adapt_command=lambda answer: self.onboard.on_fw_adapt(answer),
                on_model_chunk=lambda chunk: self.onboard.on_fw_model_chunk(chunk),
            ),
        )
        self.onboard = OnboardLearning(self.link, self.gate, start, on_reply=self._reply,
                                       read_timeout=read_timeout, answer_timeout=WAIT,
                                       log_period=3600.0)
        self.link.start()
        assert self.link.wait_up(WAIT)

    def _reply(self, reply: OnboardReply) -> None:
        with self.replied:
            self.replies.append(reply)
            self.replied.notify_all()

    def wait_replies(self, n: int) -> list[OnboardReply]:
        with self.replied:
            assert self.replied.wait_for(lambda: len(self.replies) >= n, WAIT), self.replies
            return list(self.replies)

    def signed(self, name: str, sequence: int, **fields) -> adapt.Request:
        return adapt.sign_request(self.me, ROBOT, adapt.command(name, **fields), sequence)

    def ask(self, name: str, sequence: int, **fields) -> OnboardReply:
        """Submit a signed request and wait for its reply (the next one)."""
        n = len(self.wait_replies(0))
        self.onboard.submit(self.signed(name, sequence, **fields))
        return self.wait_replies(n + 1)[n]

    def commands(self) -> list[AdaptCommand]:
        return self.fw.frames_of(AdaptCommand)

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc) -> None:
        if self.fw.hold_read is not None:
            self.fw.hold_read.set()  # the stand-in's reader may wait there
        for part in (self.onboard, self.link, self.fw):
            part.close()
        self.port.unplug()


@pytest.fixture
def rig(tmp_path):
    with Rig(tmp_path) as r:
        yield r


@pytest.fixture
def caplog_info(caplog):
    caplog.set_level(logging.INFO, logger=LOGGER)
    return caplog


def test_a_trusted_on_is_sent_and_answered_with_its_sequence(rig, caplog_info):
    reply = rig.ask("reinforce", NOW, rate=200)
    assert (reply.sequence, reply.refused, reply.model) == (NOW, "", None)
    assert (reply.state.command, reply.state.rate) == (AdaptCommand.REINFORCE, 200)
    assert [(c.command, c.rate) for c in rig.commands()] == [(AdaptCommand.REINFORCE, 200)]
    assert rig.onboard.wanted == adapt.command("reinforce", rate=200)
    assert rig.onboard.unanswered == 0
    assert f"adapt request #{NOW} (reinforce) from adapt_request" in caplog_info.text

    # refused before anything is sent, answered at once from the caller's thread
    sent = rig.link.stats.sent
    unsigned = adapt.Request(NOW + 1, adapt.command("off"))
    rig.onboard.submit(unsigned)
    assert rig.replies[-1] == OnboardReply(NOW + 1, refused=UNSIGNED)
    assert rig.onboard.too_large("navhd/microbot/cmd/adapt", adapt.MAX_REQUEST_BYTES + 1)
    assert rig.replies[-1] == OnboardReply(0, refused=adapt.TOO_LARGE)
    assert not rig.onboard.too_large("navhd/microbot/cmd/adapt", adapt.MAX_REQUEST_BYTES)
    assert rig.link.stats.sent == sent and rig.onboard.wanted is not None
    assert f"refusing adapt request #{NOW + 1} (off) from adapt_request (unsigned)" in (
        caplog_info.text)

    # a relink re-arms what is wanted (sequence 0); an OFF ends it for good
    assert rig.onboard.rearm()
    again = rig.wait_replies(4)[3]
    assert (again.sequence, again.state.command, again.state.rate) == (
        0, AdaptCommand.REINFORCE, 200)
    off = rig.ask("off", NOW + 2)
    assert (off.sequence, off.state.command) == (NOW + 2, AdaptCommand.OFF)
    assert rig.onboard.wanted is None and not rig.onboard.rearm()


def test_the_firmwares_own_rollback_ends_learning_with_a_sequence_0_reply(tmp_path, caplog_info):
    start = adapt.command("imitation", rate=30)
    with Rig(tmp_path, start=start) as rig:
        armed = rig.wait_replies(1)[0]  # link-up sent the start-up command
        assert (armed.sequence, armed.state.command) == (0, AdaptCommand.IMITATION)
        assert rig.onboard.wanted == start
        rig.fw.send(AdaptCommand(command=AdaptCommand.OFF, rolled_back=1, reward_avg=-6000,
                                 frames=40, updates=7))
        news = rig.wait_replies(2)[1]
        assert news.sequence == 0 and news.refused == "" and news.state.rolled_back == 1
        assert rig.onboard.wanted is None and not rig.onboard.rearm()
        assert "rolled its learning back by itself (running reward -23.44 after 40 frames, " \
               "7 updates); learning is off" in caplog_info.text


def test_a_read_assembles_the_chunks_into_the_reply(rig, caplog_info):
    reply = rig.ask("read", NOW)
    assert (reply.sequence, reply.refused) == (NOW, "")
    assert reply.model.blob == rig.blob and reply.model.version == 1
    assert reply.state.command == AdaptCommand.OFF  # the firmware's answer to READ goes with it
    assert not rig.onboard.reading and rig.onboard.unexpected_chunks == 0
    assert f"read back model v1 from the firmware ({len(rig.blob)} bytes) for request #{NOW}" \
        in caplog_info.text


def test_a_second_read_while_one_is_in_progress_is_refused_busy(rig):
    rig.fw.hold_read = threading.Event()
    rig.onboard.submit(rig.signed("read", NOW))
    rig.fw.wait(lambda: any(c.command == AdaptCommand.READ for c in rig.commands()), "READ")
    assert rig.onboard.reading
    rig.onboard.submit(rig.signed("read", NOW + 1))
    assert rig.replies == [OnboardReply(NOW + 1, refused=adapt.BUSY)]  # at once, nothing sent
    rig.fw.hold_read.set()
    first = rig.wait_replies(2)[1]
    assert first.sequence == NOW and first.model.blob == rig.blob
    assert not rig.onboard.reading
    again = rig.ask("read", NOW + 2)  # free again
    assert again.sequence == NOW + 2 and again.model.blob == rig.blob
    assert rig.gate.refused()[adapt.BUSY] == 1


def test_a_read_that_times_out_is_refused_and_late_chunks_are_counted(tmp_path, caplog_info):
    with Rig(tmp_path, read_timeout=0.2) as rig:
        rig.fw.read_chunks = False
        reply = rig.ask("read", NOW)
        assert reply.sequence == NOW and reply.model is None
        assert reply.refused == "read-back failed: no whole read-back within 0.2 s (0 bytes)"
        assert not rig.onboard.reading  # (READ's answer may come after 0.2 s: not checked)
        chunks = chunk_blob(1, rig.blob)
        for chunk in chunks:  # too late: nobody asks for them any more
            rig.fw.send(chunk)
        rig.fw.send(AdaptCommand(command=AdaptCommand.OFF))  # news after them, in order
        assert rig.wait_replies(2)[1].sequence == 0
        assert rig.onboard.unexpected_chunks == len(chunks) > 1
        assert caplog_info.text.count("a ModelChunk from the firmware with no read-back") == 1


def test_close_ends_a_read_back_in_progress_without_a_reply(rig):
    rig.fw.hold_read = threading.Event()
    rig.onboard.submit(rig.signed("read", NOW))
    rig.fw.wait(lambda: any(c.command == AdaptCommand.READ for c in rig.commands()), "READ")
    rig.onboard.close()
    assert not rig.onboard.reading and rig.replies == []


def label(source: int = Action.SOURCE_TELEOP, reason: int = Action.REASON_COMMANDED,
          **fields) -> Action:
    return Action(header=Stamp(7, 0), action=Action.FORWARD_LEFT, source=source, reason=reason,
                  **fields)


def test_a_label_is_forwarded_only_while_learning_from_labels(rig, caplog_info):
    assert not rig.onboard.label(label())  # learning off
    rig.ask("reinforce", NOW)
    assert not rig.onboard.label(label())  # learning from the reward only
    rig.ask("imitation+reinforce", NOW + 1)
    assert not rig.onboard.label(label(source=Action.SOURCE_FIRMWARE))
    assert not rig.onboard.label(label(reason=Action.REASON_GREEDY))
    assert not rig.onboard.label(label(scores=[1.0]))  # cannot be encoded: logged
    assert not rig.onboard.label(label(scores=[2.0]))  # ... once
    assert rig.onboard.label(label())
    rig.fw.wait(lambda: rig.fw.frames_of(Action), "the label")
    rig.ask("off", NOW + 2)
    assert not rig.onboard.label(label())
    rig.ask("status", NOW + 3)  # answered after everything sent before it
    (got,) = rig.fw.frames_of(Action)
    assert (got.header, got.action, got.reason) == (
        Stamp(7, 0), Action.FORWARD_LEFT, Action.REASON_COMMANDED)
    assert caplog_info.text.count("cannot forward a label") == 1


def test_concurrent_requests_and_rearms_keep_each_answer_with_its_request(rig):
    """Two threads submit signed ON requests (rate i, sequence BASE + i) racing for the gate's
    floor, one of them re-arming between its requests, while the link's thread pairs answers:
    every request gets one reply, and each answer is the one to its own command."""
    n, base = 120, NOW - 200
    rearmed = []
    start = threading.Barrier(2)

    def submit(first: int) -> None:
        start.wait(WAIT)
        for i in range(first, n, 2):
            name = "imitation" if i % 3 else "reinforce"
            rig.onboard.submit(rig.signed(name, base + i, rate=i))
            if first:
                rearmed.append(rig.onboard.rearm())

    threads = [threading.Thread(target=submit, args=(k,)) for k in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(WAIT)
    replies = rig.wait_replies(n + sum(rearmed))
    assert len(replies) == n + sum(rearmed)
    by_sequence = {r.sequence: r for r in replies if r.sequence}
    assert sorted(by_sequence) == [base + i for i in range(n)]  # one reply each
    accepted = {s - base for s, r in by_sequence.items() if not r.refused}
    for s, r in by_sequence.items():
        i = s - base
        if r.refused:
            assert r.refused == NOT_NEWER and r.state is None
        else:
            want = AdaptCommand.IMITATION if i % 3 else AdaptCommand.REINFORCE
            assert (r.state.command, r.state.rate) == (want, i), (i, r)
    rearms = [r for r in replies if not r.sequence]
    assert len(rearms) == sum(rearmed) and all(r.state.rate in accepted for r in rearms)
    assert accepted and rig.onboard.unanswered == 0
    assert rig.onboard.wanted.rate == max(accepted)  # the newest admitted one is wanted
