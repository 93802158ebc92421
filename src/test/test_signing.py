"""Ed25519 model signatures: what verifies, and each cause of a refusal."""

import os
import stat

import pytest

from navhd.security import signing as sg

FMT = 1


@pytest.fixture
def keys(tmp_path):
    key, pub = sg.generate_keypair(tmp_path / "keys")
    return sg.Signer.from_file(key), pub


def test_generated_private_key_is_owner_only_and_the_public_key_beside_it(tmp_path):
    key, pub = sg.generate_keypair(tmp_path)
    assert stat.S_IMODE(os.stat(key).st_mode) == 0o600
    assert pub.read_text().startswith("-----BEGIN PUBLIC KEY-----")
    with pytest.raises(FileExistsError):
        sg.generate_keypair(tmp_path)
    assert sg.ensure_keypair(tmp_path)[2] is False


def test_a_signed_newer_update_verifies_and_moves_the_version(keys):
    signer, pub = keys
    store = sg.TrustStore.from_files([str(pub.parent)], running_version=3)
    sig = signer.sign(4, FMT, b"model")
    store.check(4, FMT, b"model", sig.key_id, sig.signature)
    store.accept(4)
    assert store.running_version == 4 and not store.refused


@pytest.mark.parametrize("tamper, cause", [
    (lambda v, d, k, s: (v, d, "", b""), sg.UNSIGNED),
    (lambda v, d, k, s: (v, d, "0123456789abcdef", s), sg.UNKNOWN_KEY),
    (lambda v, d, k, s: (v, d + b"!", k, s), sg.BAD_SIGNATURE),       # other bytes
    (lambda v, d, k, s: (v + 1, d, k, s), sg.BAD_SIGNATURE),          # relabelled version
    (lambda v, d, k, s: (v, d, k, s[:-1]), sg.BAD_SIGNATURE),         # truncated
    (lambda v, d, k, s: (v, d, k, bytes(64)), sg.BAD_SIGNATURE),
])
def test_each_forgery_is_refused_with_its_cause(keys, tamper, cause):
    signer, pub = keys
    store = sg.TrustStore.from_files([str(pub)])
    sig = signer.sign(7, FMT, b"weights")
    v, d, k, s = tamper(7, b"weights", sig.key_id, sig.signature)
    with pytest.raises(sg.SignatureError) as err:
        store.check(v, FMT, d, k, s)
    assert err.value.cause == cause and store.refused[cause] == 1


def test_a_replayed_or_older_signed_update_is_not_newer(keys):
    signer, pub = keys
    store = sg.TrustStore.from_files([str(pub)], running_version=0)
    sig = signer.sign(5, FMT, b"m5")
    store.check(5, FMT, b"m5", sig.key_id, sig.signature)
    store.accept(5)
    for version, data in ((5, b"m5"), (2, b"m2")):
        s = signer.sign(version, FMT, data)
        with pytest.raises(sg.SignatureError) as err:
            store.check(version, FMT, data, s.key_id, s.signature)
        assert err.value.cause == sg.NOT_NEWER
    assert store.refused[sg.NOT_NEWER] == 2


def test_a_key_of_another_workspace_is_unknown(tmp_path, keys):
    _, pub = keys
    other = sg.Signer.from_file(sg.generate_keypair(tmp_path / "other")[0])
    sig = other.sign(1, FMT, b"x")
    with pytest.raises(sg.SignatureError) as err:
        sg.TrustStore.from_files([str(pub)]).check(1, FMT, b"x", sig.key_id, sig.signature)
    assert err.value.cause == sg.UNKNOWN_KEY


def test_detached_signature_file_round_trip_and_corruption(tmp_path, keys):
    signer, pub = keys
    model = tmp_path / "model.pt"
    model.write_bytes(b"checkpoint bytes")
    assert sg.read_signature(model) is None
    sg.write_signature(model, signer, 9, FMT)
    sig, version, fmt = sg.read_signature(model)
    sg.TrustStore.from_files([str(pub)]).check(version, fmt, model.read_bytes(), sig.key_id,
                                               sig.signature)
    sg.signature_path(model).write_text("{not json")
    with pytest.raises(sg.SignatureError):
        sg.read_signature(model)


def test_bad_key_files_are_clear_errors(tmp_path):
    (tmp_path / "junk.pub").write_text("nope")
    with pytest.raises(ValueError, match="not a readable PEM public key"):
        sg.TrustStore.from_files([str(tmp_path)])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no public keys"):
        sg.TrustStore.from_files([str(tmp_path / "empty")])
    with pytest.raises(ValueError, match="not a readable PEM public key"):
        sg.TrustStore.from_files([str(tmp_path / "missing.pub")])
