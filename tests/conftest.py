"""Session-wide settings for the cross-package tests.

DDS discovery stays on this host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: the default multicasts
out of the network interface) and each test run gets its own ROS_DOMAIN_ID, so concurrent runs (two
checkouts, CI beside a developer) never hear each other. Child processes inherit both.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)
if "NAVHD_TEST_DOMAIN_ID" not in os.environ:
    # 1..100: inside the range every DDS vendor accepts; pid-derived, so unique among live runs.
    os.environ["NAVHD_TEST_DOMAIN_ID"] = str(1 + os.getpid() % 100)
os.environ["ROS_DOMAIN_ID"] = os.environ["NAVHD_TEST_DOMAIN_ID"]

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
