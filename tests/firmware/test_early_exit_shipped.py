"""The shipped early-exit model (models/navhd_early_exit, issue 16; docs/EARLY_TERMINATION.md,
round 6) in the real firmware: its blob is what `navhd export --early-exit stat` writes from the
shipped checkpoint, linked in it keeps navhd_fw_lite within issue 16's 10,445 B, and the QEMU
image, sent it in ModelChunk frames, answers RangeArrays as the Python reference decides while
stopping early."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from qemu_board import build_image
from test_early_exit_firmware import answer_with

from navhd.export import fixed_point as fp

pytestmark = pytest.mark.firmware
REPO = Path(__file__).resolve().parents[2]
CHECKPOINT = REPO / "models" / "navhd_early_exit" / "model.pt"
EXPORT = REPO / "firmware" / "models" / "early_exit"
FLASH_TARGET = 10_445  # issue 16: the whole image within 10.2 kB


def _blob() -> bytes:
    return (EXPORT / "navhd_model.bin").read_bytes()


def test_the_shipped_blob_is_the_exporters_from_the_shipped_checkpoint(tmp_path):
    subprocess.run([sys.executable, "-m", "navhd_bringup", "export", "--model", str(CHECKPOINT),
                    "--out", str(tmp_path), "--early-exit", "stat", "--no-sign"],
                   check=True, capture_output=True, timeout=300)
    assert (tmp_path / "navhd_model.bin").read_bytes() == _blob()
    model = fp.from_blob(_blob())
    assert model.early_exit is not None and model.early_exit.rule == fp.RULE_STAT
    assert model.early_exit.count == 1  # one checkpoint: the flash budget holds one


def test_the_early_exit_image_fits_the_flash_target():
    elf = build_image("nrf52833", "navhd_fw_lite", model_dir=EXPORT)
    out = subprocess.run(["arm-none-eabi-size", "-B", str(elf)], capture_output=True,
                         text=True, check=True).stdout.splitlines()[1].split()
    text, data = int(out[0]), int(out[1])
    assert text + data <= FLASH_TARGET, (text, data)


def test_qemu_answers_with_the_shipped_early_exit_model(qemu_link):
    model = fp.from_blob(_blob())
    dims = answer_with(qemu_link, model, seed=11)
    assert (dims < model.n).mean() > 0.5, dims  # most decisions stop at the checkpoint
