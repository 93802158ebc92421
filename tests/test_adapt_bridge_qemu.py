"""On-board learning through bridge_node: the REAL firmware image under QEMU, the real bridge_node
process over DDS, and the real `navhd adapt read` command.

Only a request signed by a trusted key, newer than the last, reaches the firmware: unsigned,
forged (another key), another robot's and replayed requests are refused, answered with their
cause and logged, and learning stays off. A signed ON turns it on; too-close frames (the
on-board reward) change C; `navhd adapt read` reads the model back, and it is the Python
reference's adapted blob bit for bit, saved as a checkpoint whose decisions are the firmware's.
A signed ROLLBACK puts the flashed model back. Frames go one at a time (each answered before the
next), so the reference replays exactly what the firmware saw.
"""

from __future__ import annotations

import contextlib
import json
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.firmware, pytest.mark.slow, pytest.mark.ros]

ROBOT = "navhd_test"  # bridge_node's robot name in the test namespace /navhd_test
SEED = 16
RATE, STEP, CLOSE_MM = 200, 8, 300
ON = dict(rate=RATE, max_step=STEP, close_mm=CLOSE_MM, rollback_below=-32000)


@pytest.fixture
def qemu(firmware_image) -> Iterator:
    from qemu_board import Qemu

    with Qemu(firmware_image) as q:
        yield q


@pytest.fixture
def keys(tmp_path):
    from navhd.security.signing import Signer, generate_keypair

    key, pub = generate_keypair(tmp_path / "keys")
    rogue, _ = generate_keypair(tmp_path / "rogue")
    return key, pub, Signer.from_file(key), Signer.from_file(rogue)


def request_msg(req):
    from navhd_msgs.msg import AdaptCommand, AdaptRequest

    c = req.command
    return AdaptRequest(sequence=req.sequence, key_id=req.key_id, signature=list(req.signature),
                        command=AdaptCommand(command=c.command, rate=c.rate,
                                             max_step=c.max_step, close_mm=c.close_mm,
                                             rollback_below=c.rollback_below))


class Robot:
    """bridge_node (its own process) on the QEMU firmware, seen from this test's ROS node."""

    def __init__(self, proc, lst, signer) -> None:
        from navhd.ros import interface as ri
        from navhd_msgs.msg import Action, AdaptReply, AdaptRequest, RangeArray

        self.proc, self.lst, self.signer, self.ri = proc, lst, signer, ri
        lst.subscribe(Action, ri.ACTION, ri.COMMAND_QOS)
        lst.subscribe(AdaptReply, ri.ADAPT_REPLY, ri.REPLY_QOS)
        self.frames = lst.publisher(RangeArray, ri.RANGE_ARRAY, ri.SENSOR_QOS)
        self.requests = lst.publisher(AdaptRequest, ri.ADAPT_REQUEST, ri.REQUEST_QOS)
        self.labels = lst.publisher(Action, ri.ACTION, ri.COMMAND_QOS)
        self.stamps = iter(range(1000, 100000))
        self.seq = iter(range(int(time.time()), 2**32))
        self.sent: dict[int, list[float]] = {}
        lst.wait_for(lambda: "link up" in proc.output and self.requests.get_subscription_count()
                     and self.frames.get_subscription_count(), 30, "the bridge up", [proc])
        # best effort: the first frames can be lost while the readers are wired in
        self.resend(lambda: self.frames.publish(self._frame(1, [2.0] * 8)),
                    lambda: self.answers(1), "a first Action", 0.2)

    def _frame(self, stamp: int, ranges):
        from navhd_msgs.msg import RangeArray

        msg = RangeArray(ranges=[float(r) for r in ranges])
        msg.header.stamp.sec = stamp
        return msg

    def resend(self, send, predicate, what: str, period: float):
        from waiting import resend_until

        return resend_until(send, predicate, 15, what, [self.proc], period=period)

    def answers(self, stamp: int) -> list:
        return [a for a in self.lst.messages(self.ri.ACTION)
                if a.header.stamp.sec == stamp and a.source == a.SOURCE_FIRMWARE]

    def decide(self, ranges) -> int:
        """One frame, answered before the next (resent only after 2 s: QEMU takes ms)."""
        stamp = next(self.stamps)
        self.sent[stamp] = list(ranges)
        msg = self._frame(stamp, ranges)
        return self.resend(lambda: self.frames.publish(msg), lambda: self.answers(stamp),
                           f"the firmware's Action on frame {stamp}", 2.0)[0].action

    def ask(self, req):
        """Publish a request (reliable, once) and wait for its (next) reply."""
        def replies() -> list:
            return [r for r in self.lst.messages(self.ri.ADAPT_REPLY)
                    if r.sequence == req.sequence]

        seen = len(replies())
        self.requests.publish(request_msg(req))
        return self.lst.wait_for(lambda: replies()[seen:], 10,
                                 f"the reply to request #{req.sequence}", [self.proc])[0]

    def signed(self, name: str, **kw):
        from navhd.bridge import adapt

        return adapt.sign_request(self.signer, ROBOT, adapt.command(name, **kw), next(self.seq))


@contextlib.contextmanager
def robot(qemu, pub, signer, **params) -> Iterator[Robot]:
    from rosgraph import listener, nodes

    bridge = {"port": qemu.url, "mode": "host_driven", "zenoh_mode": "off",
              "trusted_keys": [str(pub)], "silence_timeout": 5.0, **params}
    with nodes(("navhd", "bridge_node", bridge)) as procs, listener() as lst:
        yield Robot(procs[0], lst, signer)


def test_signed_adaptation_read_back_and_rollback(qemu, keys, tmp_path, capsys):
    from navhd_bringup.cli import main as cli_main
    from navhd_bringup.qemu import shipped_blob
    from rosgraph import Process
    from waiting import wait_for

    from navhd.bridge import adapt
    from navhd.checkpoint import load_checkpoint
    from navhd.export import adapt as ref_adapt
    from navhd.export.fixed_point import decide, from_blob, observe_q15, ranges_to_mm
    from navhd.policy import Policy
    from navhd.security.signing import BAD_SIGNATURE, NOT_NEWER, UNKNOWN_KEY, UNSIGNED

    key, pub, me, rogue = keys
    rng = np.random.default_rng(SEED)
    flashed = shipped_blob()
    model = from_blob(flashed)
    with robot(qemu, pub, me) as r:
        proc, procs, seq, ask, signed = r.proc, [r.proc], r.seq, r.ask, r.signed
        decide_on = r.decide
        probes = [rng.uniform(0.35, 4.0, 8).round(3).tolist() for _ in range(12)]
        before = [decide_on(p) for p in probes]
        assert before == [decide(model, p)[0] for p in probes]

        on = ON
        forged = {
            UNSIGNED: adapt.Request(next(seq), adapt.command("reinforce", **on)),
            UNKNOWN_KEY: adapt.sign_request(rogue, ROBOT, adapt.command("reinforce", **on),
                                            next(seq)),
            BAD_SIGNATURE: adapt.sign_request(me, "another_robot",
                                              adapt.command("reinforce", **on), next(seq)),
        }
        for cause, req in forged.items():
            assert ask(req).refused == cause
            assert f"refusing adapt request #{req.sequence} " in proc.output
        status = ask(signed("status"))
        assert status.refused == "" and status.state.command == 0  # learning still off
        turn_on = signed("reinforce", **on)
        assert ask(turn_on).state.command == adapt.AdaptCommand.REINFORCE
        assert ask(turn_on).refused == NOT_NEWER  # the same request again: a replay
        wait_for(lambda: all(f"({c})" in proc.output for c in (*forged, NOT_NEWER)), 5,
                 "each refusal cause logged", procs)

        learner = ref_adapt.Learner(model, ref_adapt.REINFORCE, RATE, STEP, CLOSE_MM, -32000)
        for t in range(30):
            ranges = rng.uniform(0.35, 4.0, 8).round(3)
            if t % 3 == 2:
                ranges[rng.integers(8)] = 0.1  # too close: the last action is punished
            want, _ = learner.decide((0, 0), observe_q15(ranges, model))
            assert decide_on(ranges) == want, t
            learner.observe(ref_adapt.nearest_mm(ranges_to_mm(ranges)))
        assert learner.updates >= 5
        learnt = [a for t in r.sent for a in r.answers(t)]
        assert len(learnt) == len(r.sent), "a frame answered twice: the replay would differ"
        off = ask(signed("off"))
        assert (off.state.command, off.state.updates, off.state.frames) == (
            0, learner.updates, learner.frames)

        # `navhd adapt read`, in this process (torch is loaded here already: as its own
        # process, importing torch alone took 18 s on this loaded 2-core machine)
        out = tmp_path / "read"
        capsys.readouterr()
        assert cli_main(["adapt", "read", "--out", str(out), "--namespace", "/navhd_test",
                         "--key", str(key), "--sequence", str(next(seq))]) == 0
        result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert result["signed"] and result["learning"] == "off"
        adapted = (out / "navhd_model.bin").read_bytes()
        assert adapted == ref_adapt.adapted_blob(flashed, learner.c_q, learner.k_q)
        assert adapted != flashed
        assert (out / "model.pt.sig").is_file()
        policy = Policy.from_checkpoint(load_checkpoint(out / "model.pt", expect_d=8))
        assert policy.model_name == "navhd-fixed"
        after = [decide_on(p) for p in probes]
        reference = [decide(from_blob(adapted), p)[0] for p in probes]
        obs = np.clip(np.array(probes) / (model.max_range_mm / 1000), 0, 1).astype(np.float32)
        assert policy.act(obs)[0].tolist() == reference == after
        assert int(np.sum(from_blob(adapted).c_q != model.c_q)) > 100

        # `navhd adapt rollback` as the operator runs it (no torch: a few s)
        cli = Process([str(Path(sys.executable).parent / "navhd"), "adapt", "rollback",
                       "--namespace", "/navhd_test", "--key", str(key), "--sequence",
                       str(next(seq))], name="navhd adapt rollback")
        wait_for(lambda: not cli.alive(), 30, "navhd adapt rollback to finish", procs)
        assert cli.stop() == 0, cli.output
        assert json.loads(cli.output.strip().splitlines()[-1])["refused"] == ""
        read = ask(signed("read"))
        assert read.refused == "" and bytes(read.model.data) == flashed
        assert [decide_on(p) for p in probes] == before


def test_startup_imitation_takes_labels_and_a_flood_cannot_hold_off_a_rollback(qemu, keys):
    from waiting import wait_for

    from navhd.bridge import adapt
    from navhd.security.signing import UNSIGNED
    from navhd_msgs.msg import Action

    _, pub, me, _ = keys
    start = {"adapt": "imitation", "adapt_rate": RATE, "adapt_max_step": STEP}
    with robot(qemu, pub, me, **start) as r:
        # the start-up command, answered by the firmware at link-up (reply sequence 0)
        imitation = adapt.AdaptCommand.IMITATION
        r.lst.wait_for(lambda: [m for m in r.lst.messages(r.ri.ADAPT_REPLY)
                                if m.sequence == 0 and m.state.command == imitation],
                       10, "learning from labels at start-up", [r.proc])
        rng = np.random.default_rng(SEED + 1)
        for _ in range(6):
            ranges = rng.uniform(0.35, 4.0, 8).round(3)
            chosen = r.decide(ranges)
            label = Action(action=(chosen + 1) % 4, scores=[math.nan] * 4, model_version=0,
                           source=Action.SOURCE_TELEOP, reason=Action.REASON_COMMANDED)
            label.header.stamp.sec = max(r.sent)  # the decision it corrects
            r.labels.publish(label)
        # labels and frames travel on two topics: a label lands within two decisions
        wait_for(lambda: r.ask(r.signed("status")).state.updates >= 1, 10,
                 "a label applied on board", [r.proc], poll=0.1)
        # 150 unsigned requests at once, then a signed ROLLBACK: answered, learning off
        junk = request_msg(adapt.Request(next(r.seq), adapt.command("imitation", **ON)))
        for _ in range(150):
            r.requests.publish(junk)
        back = r.ask(r.signed("rollback"))
        assert back.refused == "" and back.state.command == adapt.AdaptCommand.OFF
        assert r.ask(r.signed("status")).state.command == adapt.AdaptCommand.OFF
        assert f"({UNSIGNED})" in r.proc.output
