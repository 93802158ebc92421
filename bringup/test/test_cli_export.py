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
