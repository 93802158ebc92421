"""Session-wide fixtures of the cross-package tests; the DDS isolation is in ../conftest.py."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent / "helpers"))


import pytest  # noqa: E402


@pytest.fixture(scope="session")
def untrained_checkpoint(tmp_path_factory) -> Path:
    """A NavHD checkpoint (seeded init, default 8-sonar layout): enough to exercise the nodes."""
    import torch

    from navhd.checkpoint import save_checkpoint
    from navhd.layout import default_layout
    from navhd.models import build

    torch.manual_seed(0)
    model = build("navhd", d=8)
    path = tmp_path_factory.mktemp("models") / "untrained.pt"
    save_checkpoint(
        path,
        model_name="navhd",
        hyper=model.hyper,
        layout=default_layout(),
        model=model,
        extra={"model_version": 1},
    )
    return path


@pytest.fixture(scope="module")
def firmware_image() -> Path:
    """The mps2-an386 app image QEMU boots (built once per worker; skips without the tools)."""
    from qemu_board import qemu_image

    return qemu_image()


@pytest.fixture(scope="module")
def exported(untrained_checkpoint, tmp_path_factory):
    """version -> a FORMAT_FIXED_POINT blob of the untrained model, as `navhd export` makes it
    (each version made once per module)."""
    from navhd_sim.rollouts import simulated_ranges

    from navhd.export.exporter import export_checkpoint

    out = tmp_path_factory.mktemp("exported")
    blobs: dict[int, bytes] = {}

    def blob(version: int) -> bytes:
        if version not in blobs:
            report = export_checkpoint(untrained_checkpoint, out / f"v{version}",
                                       version=version, frames=simulated_ranges,
                                       observations=200)
            blobs[version] = Path(report.blob).read_bytes()
        return blobs[version]

    return blob
