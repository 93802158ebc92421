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
