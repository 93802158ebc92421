"""FirmwareGate: which model updates from the network reach the bridge's uploader.

The uploader here is a stand-in that checks each blob as ModelUploader does (check_blob) and
records it; the gate's rules are the point: hot swap disabled without keys, the development
switch, trusted keys (unsigned / unknown key / bad signature / not newer than the firmware's
model), the floor after a reboot, an update that arrives before the firmware has reported.
"""

from __future__ import annotations

import threading
import zlib
from collections import Counter

import pytest
from test_bridge import make_blob

from navhd.bridge import FirmwareGate, Outcome, Submitted, check_blob
from navhd.bridge.gate import FORMAT_FIXED_POINT
from navhd.model_gate import CRC_MISMATCH, INVALID_MODEL, NO_TRUSTED_KEYS, WRONG_FORMAT, Update
from navhd.security.signing import (
    BAD_SIGNATURE,
    NOT_NEWER,
    UNKNOWN_KEY,
    UNSIGNED,
    Signer,
    TrustStore,
    generate_keypair,
)


class FakeUploader:
    """What FirmwareGate needs of a ModelUploader: submit(), checking as the firmware will."""

    def __init__(self, num_sensors: int = 8) -> None:
        self.num_sensors = num_sensors
        self.submitted: list[int] = []

    def submit(self, version: int, blob: bytes, crc32: int):
        checked = check_blob(version, blob, crc32, self.num_sensors)
        self.submitted.append(version)
        return checked, Submitted.SENDING


def update(version: int, signer: Signer | None = None, *, blob_version: int | None = None,
           d: int = 8, fmt: int = FORMAT_FIXED_POINT, crc_flip: int = 0) -> Update:
    blob = make_blob(version if blob_version is None else blob_version, d=d)
    kid, sig = "", b""
    if signer is not None:
        signature = signer.sign(version, fmt, blob)
        kid, sig = signature.key_id, signature.signature
    return Update(version, fmt, blob, zlib.crc32(blob) ^ crc_flip, kid, sig, origin="test")


@pytest.fixture(scope="module")
def keys(tmp_path_factory) -> dict[str, tuple[Signer, str]]:
    folder = tmp_path_factory.mktemp("keys")
    out = {}
    for name in ("owner", "stranger"):
        key, pub = generate_keypair(folder, name)
        out[name] = (Signer.from_file(key), str(pub))
    return out


def make_gate(trusted: list[str] | None = None, allow_unsigned: bool = False,
              reported: int | None = 1) -> tuple[FirmwareGate, FakeUploader, list[Outcome]]:
    uploader = FakeUploader()
    outcomes: list[Outcome] = []
    trust = TrustStore.from_files(trusted) if trusted else None
    gate = FirmwareGate(uploader, trust, allow_unsigned, on_outcome=outcomes.append)  # type: ignore[arg-type]
    if reported is not None:
        gate.firmware_reports(reported)
    return gate, uploader, outcomes


def cause(outcome: Outcome) -> str | None:
    return None if outcome.refused is None else outcome.refused.cause


def test_without_keys_or_switch_nothing_passes():
    gate, uploader, _ = make_gate()
    assert gate.mode == "hot swap disabled"
    for v in (2, 3, 2**32 - 1):
        assert cause(gate.submit(update(v))) == NO_TRUSTED_KEYS
    assert uploader.submitted == []
    assert gate.refused() == Counter({NO_TRUSTED_KEYS: 3})


def test_the_development_switch_takes_any_newer_blob_and_only_newer(keys):
    gate, uploader, _ = make_gate(allow_unsigned=True)
    assert gate.allow_unsigned and "UNSIGNED" in gate.mode
    ok = gate.submit(update(2))
    assert ok.refused is None and ok.submitted is Submitted.SENDING
    assert cause(gate.submit(update(2))) == NOT_NEWER
    assert cause(gate.submit(update(1))) == NOT_NEWER
    assert gate.submit(update(7, keys["stranger"][0])).refused is None  # a signature is ignored
    assert uploader.submitted == [2, 7]


def test_trusted_keys_refuse_unsigned_strangers_forgeries_and_replays(keys):
    owner, stranger = keys["owner"][0], keys["stranger"][0]
    gate, uploader, _ = make_gate([keys["owner"][1]])
    assert cause(gate.submit(update(5))) == UNSIGNED
    assert cause(gate.submit(update(5, stranger))) == UNKNOWN_KEY
    relabelled = update(3, owner)  # the owner's v3, relabelled v9 by someone without the key
    forged = Update(9, relabelled.fmt, relabelled.data, relabelled.crc32, relabelled.key_id,
                    relabelled.signature, "test")
    assert cause(gate.submit(forged)) == BAD_SIGNATURE
    assert uploader.submitted == []
    assert gate.submit(update(3, owner)).refused is None
    assert gate.submit(update(5, owner)).refused is None
    assert cause(gate.submit(update(3, owner))) == NOT_NEWER  # a captured older one
    assert cause(gate.submit(update(5, owner))) == NOT_NEWER  # the same one again
    assert uploader.submitted == [3, 5]
    assert gate.refused() == Counter({UNSIGNED: 1, UNKNOWN_KEY: 1, BAD_SIGNATURE: 1,
                                      NOT_NEWER: 2})


def test_the_floor_is_the_firmwares_model_or_the_newest_sent_whichever_is_higher(keys):
    owner = keys["owner"][0]
    gate, uploader, _ = make_gate([keys["owner"][1]], reported=4)
    assert gate.floor == 4
    assert cause(gate.submit(update(4, owner))) == NOT_NEWER  # the firmware runs v4 already
    assert gate.submit(update(6, owner)).refused is None
    # A reboot: the firmware comes back with its flash model v1 while the bridge re-sends v6;
    # the owner's older v5 must not slip in meanwhile.
    gate.firmware_reports(1)
    assert gate.floor == 6
    assert cause(gate.submit(update(5, owner))) == NOT_NEWER
    # A firmware flashed with a newer model than anything sent raises the floor.
    gate.firmware_reports(20)
    assert cause(gate.submit(update(8, owner))) == NOT_NEWER
    assert gate.submit(update(21, owner)).refused is None
    assert uploader.submitted == [6, 21]


def test_each_cause_is_first_once_and_every_refusal_counted(keys):
    gate, _, outcomes = make_gate([keys["owner"][1]])
    for _ in range(4):
        gate.submit(update(5))
    gate.submit(update(5, keys["stranger"][0]))
    assert [o.first_of_cause for o in outcomes] == [True, False, False, False, True]
    assert gate.refused() == Counter({UNSIGNED: 4, UNKNOWN_KEY: 1})


def test_format_crc_and_what_the_firmware_would_refuse_are_refused_too(keys):
    owner = keys["owner"][0]
    gate, uploader, _ = make_gate([keys["owner"][1]])
    assert cause(gate.submit(update(5, owner, fmt=1))) == WRONG_FORMAT
    assert cause(gate.submit(update(5, owner, crc_flip=1))) == CRC_MISMATCH
    # Signed and newer, but the blob says v4 inside, or takes 6 sensors: the firmware would
    # refuse it, so it is not sent, and it does not raise the floor.
    assert cause(gate.submit(update(5, owner, blob_version=4))) == INVALID_MODEL
    assert cause(gate.submit(update(6, owner, d=6))) == INVALID_MODEL
    assert uploader.submitted == [] and gate.floor == 1
    assert gate.submit(update(5, owner)).refused is None


def test_an_update_before_the_firmware_reported_waits_for_its_version(keys):
    owner = keys["owner"][0]
    gate, uploader, outcomes = make_gate([keys["owner"][1]], reported=None)
    assert gate.floor is None
    assert cause(gate.submit(update(3))) == UNSIGNED  # refused at once: no version needed
    assert gate.submit(update(3, owner)).waiting
    assert cause(gate.submit(update(2, owner))) == NOT_NEWER  # older than the one waiting
    assert gate.submit(update(5, owner)).waiting  # the newest waits
    assert uploader.submitted == []
    decided = gate.firmware_reports(7)  # the firmware runs v7: v5 would be a downgrade
    assert decided is not None and cause(decided) == NOT_NEWER and outcomes[-1] is decided
    assert uploader.submitted == [] and gate.firmware_reports(7) is None

    gate, uploader, _ = make_gate([keys["owner"][1]], reported=None)
    assert gate.submit(update(5, owner)).waiting
    decided = gate.firmware_reports(1)
    assert decided is not None and decided.submitted is Submitted.SENDING
    assert uploader.submitted == [5] and gate.floor == 5


def test_two_threads_cannot_submit_an_older_model_after_a_newer_one():
    """Admit and submit happen under one lock: of updates racing in, the uploader's last is the
    newest (the others are refused as not newer once it is in)."""
    gate, uploader, _ = make_gate(allow_unsigned=True)
    blobs = {v: update(v) for v in range(2, 42)}
    barrier = threading.Barrier(4)

    def push(versions) -> None:
        barrier.wait()
        for v in versions:
            gate.submit(blobs[v])

    threads = [threading.Thread(target=push, args=(list(range(2 + i, 42, 4)),))
               for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert uploader.submitted == sorted(uploader.submitted)
    assert uploader.submitted[-1] == 41
