"""The command line's tests train on the navhd package's toy env (src/test/toy_env.py, an env
spec "toy_env:make_vector") so they take seconds; torch stays on one thread."""
from __future__ import annotations

import sys
from pathlib import Path

import torch

TOY_DIR = Path(__file__).resolve().parents[2] / "src" / "test"
if str(TOY_DIR) not in sys.path:
    sys.path.insert(0, str(TOY_DIR))

torch.set_num_threads(1)
