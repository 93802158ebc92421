"""Checkpoint format: round trip, atomic write, and refusal of bad files with a named reason."""
from __future__ import annotations

import struct

import numpy as np
import pytest
import torch

from navhd.checkpoint import (
    FORMAT_VERSION,
    CheckpointError,
    checkpoint_from_bytes,
    checkpoint_to_bytes,
    load_checkpoint,
    save_checkpoint,
)
from navhd.layout import default_layout
from navhd.learn.data import TransitionArrays
from navhd.learn.dqn import DQNConfig, DQNTrainer
from navhd.models import build
from navhd.policy import Policy

LAYOUT = default_layout().to_dict()  # eight sonars, as the models' default d = 8


def _bytes(name: str = "navhd", **hyper) -> bytes:
    torch.manual_seed(0)
    model = build(name, **hyper)
    return checkpoint_to_bytes(model_name=name, hyper=model.hyper, layout=LAYOUT, model=model)


def test_round_trip_keeps_everything(tmp_path) -> None:
    torch.manual_seed(0)
    model = build("dnn", d=8, k=4)
    trainer = DQNTrainer(model, DQNConfig(batch_size=4, buffer_size=16), seed=0)
    rng = np.random.default_rng(0)
    trainer.observe(TransitionArrays(
        rng.random((8, 8), dtype=np.float32), rng.integers(0, 4, 8),
        rng.random(8, dtype=np.float32), rng.random((8, 8), dtype=np.float32),
        np.zeros(8, bool), np.zeros(8, bool)))
    trainer.update()
    digest = save_checkpoint(tmp_path / "m.pt", model_name="dnn", hyper=model.hyper,
                             layout=LAYOUT, model=model, optimizer=trainer.optimizer,
                             trainer_state=trainer.state_dict(), extra={"note": "x"})
    ckpt = load_checkpoint(tmp_path / "m.pt")
    assert ckpt.format_version == FORMAT_VERSION and ckpt.checksum == digest
    assert ckpt.model_name == "dnn" and ckpt.layout == LAYOUT and ckpt.extra == {"note": "x"}
    assert ckpt.hyper == model.hyper
    rebuilt = ckpt.build_model()
    for key, value in model.state_dict().items():
        assert torch.equal(rebuilt.state_dict()[key], value), key
    other = DQNTrainer(rebuilt, DQNConfig(batch_size=4, buffer_size=16), seed=99)
    other.load_state_dict(ckpt.trainer_state)
    assert other.updates == 1 and len(other.replay) == 8
    assert other.rng.random() == trainer.rng.random()
    assert list(tmp_path.iterdir()) == [tmp_path / "m.pt"]  # no temp file left behind


def test_bytes_and_path_give_the_same_policy(tmp_path) -> None:
    data = _bytes()
    (tmp_path / "m.pt").write_bytes(data)
    obs = np.linspace(0, 1, 8, dtype=np.float32)
    a1, s1 = Policy.from_checkpoint(data).act(obs)
    a2, s2 = Policy.from_checkpoint(tmp_path / "m.pt").act(obs)
    assert a1 == a2 and np.array_equal(s1, s2)


def test_truncated_file_is_refused(tmp_path) -> None:
    data = _bytes()
    for cut, reason in ((len(data) - 10, "truncated payload"), (30, "truncated header")):
        (tmp_path / "m.pt").write_bytes(data[:cut])
        with pytest.raises(CheckpointError, match=reason):
            load_checkpoint(tmp_path / "m.pt")


def test_corrupt_byte_is_a_checksum_mismatch() -> None:
    data = bytearray(_bytes())
    data[len(data) // 2] ^= 0xFF
    with pytest.raises(CheckpointError, match="checksum mismatch"):
        checkpoint_from_bytes(bytes(data))


def test_wrong_magic_and_version_are_refused() -> None:
    data = _bytes()
    with pytest.raises(CheckpointError, match="bad magic"):
        checkpoint_from_bytes(b"PK\x03\x04" + data[4:])
    with pytest.raises(CheckpointError, match="bad magic"):
        checkpoint_from_bytes(b"")
    bumped = data[:8] + struct.pack("<I", FORMAT_VERSION + 1) + data[12:]
    with pytest.raises(CheckpointError, match="unsupported format version 2"):
        checkpoint_from_bytes(bumped)
    with pytest.raises(CheckpointError, match="trailing bytes"):
        checkpoint_from_bytes(data + b"\0")


def test_unknown_model_and_shape_mismatch_are_refused() -> None:
    torch.manual_seed(0)
    model = build("navhd", n=64)
    data = checkpoint_to_bytes(model_name="navhd-xl", hyper=model.hyper, layout=None, model=model)
    with pytest.raises(CheckpointError, match="unknown model 'navhd-xl'"):
        checkpoint_from_bytes(data)
    lying = checkpoint_to_bytes(model_name="navhd", hyper={**model.hyper, "n": 128},
                                layout=None, model=model)
    with pytest.raises(CheckpointError, match="shape mismatch for 'B'"):
        checkpoint_from_bytes(lying).build_model()


def test_missing_file_names_the_path(tmp_path) -> None:
    with pytest.raises(CheckpointError, match="cannot read"):
        load_checkpoint(tmp_path / "nope.pt")


def test_policy_refuses_bad_observations_and_is_fast() -> None:
    import time

    policy = Policy.from_checkpoint(_bytes())
    assert policy.num_sensors == 8 and policy.model_name == "navhd" and len(policy.checksum) == 64
    policy.version = 7
    assert policy.version == 7
    with pytest.raises(ValueError, match="NaN"):
        policy.act(np.array([np.nan] * 8))
    with pytest.raises(ValueError, match="has 7 values"):
        policy.act(np.zeros(7))
    with pytest.raises(ValueError, match="outside"):
        policy.act(np.full(8, 3.0))
    actions, scores = policy.act(np.random.default_rng(0).random((5, 8), dtype=np.float32))
    assert actions.shape == (5,) and scores.shape == (5, 4)
    obs = np.full(8, 0.5, np.float32)
    for _ in range(100):
        policy.act(obs)
    t0 = time.perf_counter()
    for _ in range(500):
        policy.act(obs)
    per_call = (time.perf_counter() - t0) / 500
    assert per_call < 1e-3, f"{per_call * 1e6:.0f} us per observation"
