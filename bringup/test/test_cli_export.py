"""`navhd export` end to end: a checkpoint quantized on the simulator's frames of its own
driving, the header, blob and report it writes, and the command line's exit codes."""

import json
import re
import zlib

import pytest
import torch
from navhd_sim.rollouts import simulated_ranges

from navhd.export import fixed_point as fp
from navhd.export.exporter import export_checkpoint


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    from navhd.checkpoint import save_checkpoint
    from navhd.layout import default_layout
    from navhd.models import build

    torch.manual_seed(3)
    model = build("navhd", n=256, d=8, k=4)
    path = tmp_path_factory.mktemp("ckpt") / "model.pt"
    save_checkpoint(path, model_name="navhd", hyper=model.hyper, layout=default_layout(),
                    model=model, extra={"model_version": 12})
    return path


def test_export_writes_header_blob_report(checkpoint, tmp_path):
    report = export_checkpoint(checkpoint, tmp_path, frames=simulated_ranges, observations=400,
                               seed=1)
    blob = (tmp_path / "navhd_model.bin").read_bytes()
    header = (tmp_path / "navhd_model_blob.h").read_text()
    body = header.split("= {", 1)[1]
    assert bytes(int(x, 16) for x in re.findall(r"0x([0-9A-F]{2})", body)) == blob
    model = fp.from_blob(blob)
    assert model.version == 12 == report.model_version
    assert report.blob_crc32 == zlib.crc32(blob[:-4])
    assert report.observations == 400
    assert report.agreement > 0.95 and report.agreement_on_clear_margin > 0.99
    saved = json.loads((tmp_path / "export_report.json").read_text())
    assert saved["agreement"] == report.agreement


def test_cli_export(checkpoint, tmp_path):
    from navhd_bringup.cli import main

    rc = main(["export", "--model", str(checkpoint), "--out", str(tmp_path / "o"),
               "--observations", "300", "--version", "3"])
    assert rc in (0, 1)  # 1 only when agreement < 99%; the files are written either way
    assert fp.from_blob((tmp_path / "o" / "navhd_model.bin").read_bytes()).version == 3
    assert main(["export", "--model", str(tmp_path / "missing.pt"), "--out",
                 str(tmp_path / "x")]) == 2


def test_cli_export_signs_the_blob(checkpoint, tmp_path, monkeypatch):
    """--sign-key KEY, the workspace key by default, --no-sign; a missing key is an error."""
    from navhd_bringup.cli import main

    from navhd.security.signing import TrustStore, generate_keypair, read_signature

    key, pub = generate_keypair(tmp_path / "keys")
    monkeypatch.setenv("NAVHD_KEYS_DIR", str(tmp_path / "no-keys-here"))

    def export(out: str, *extra: str) -> int:
        return main(["export", "--model", str(checkpoint), "--out", str(tmp_path / out),
                     "--observations", "50", "--version", "7", *extra])

    assert export("signed", "--sign-key", str(key)) in (0, 1)
    blob = tmp_path / "signed" / "navhd_model.bin"
    sig, version, fmt = read_signature(blob)
    assert (version, fmt) == (7, 2)  # the blob's model version, FORMAT_FIXED_POINT
    TrustStore.from_files([str(pub)]).check(version, fmt, blob.read_bytes(), sig.key_id,
                                            sig.signature)
    # no workspace key: unsigned; the workspace key (NAVHD_KEYS_DIR/navhd_signing.key): signed
    assert export("plain") in (0, 1)
    assert read_signature(tmp_path / "plain" / "navhd_model.bin") is None
    monkeypatch.setenv("NAVHD_KEYS_DIR", str(tmp_path / "keys"))
    assert export("default") in (0, 1)
    assert read_signature(tmp_path / "default" / "navhd_model.bin")[0].key_id == sig.key_id
    assert export("opted_out", "--no-sign") in (0, 1)
    assert read_signature(tmp_path / "opted_out" / "navhd_model.bin") is None
    assert export("bad_key", "--sign-key", str(tmp_path / "missing.key")) == 2
    assert not (tmp_path / "bad_key").exists()
