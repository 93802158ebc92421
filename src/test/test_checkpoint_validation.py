"""Hostile checkpoints (issue 10): each is refused with a CheckpointError before a model is built.

Every case is a payload with a valid header and SHA-256 (anyone can compute those), so only the
payload checks stand between it and `build()`.
"""

from __future__ import annotations

import hashlib
import io
import os
import stat
import time
import tracemalloc

import pytest
import torch

from navhd.checkpoint import (
    _HEADER,
    FORMAT_VERSION,
    MAGIC,
    CheckpointError,
    checkpoint_from_bytes,
    checkpoint_to_bytes,
    save_checkpoint,
)
from navhd.layout import default_layout, ring_layout
from navhd.models import build


def _good_payload() -> dict:
    torch.manual_seed(0)
    model = build("navhd")
    return {"model_name": "navhd", "hyper": dict(model.hyper),
            "layout": default_layout().to_dict(),
            "state_dict": {k: v.clone() for k, v in model.state_dict().items()},
            "optimizer_state": None, "trainer_state": None, "extra": {}}


def _wrap(payload: dict) -> bytes:
    """A well-formed checkpoint file around any payload: right magic, length and checksum."""
    buf = io.BytesIO()
    torch.save(payload, buf)
    body = buf.getvalue()
    return _HEADER.pack(MAGIC, FORMAT_VERSION, len(body), hashlib.sha256(body).digest()) + body


def test_the_untampered_payload_loads_and_builds():
    ckpt = checkpoint_from_bytes(_wrap(_good_payload()), expect_d=8)
    assert ckpt.build_model()(torch.zeros(1, 8)).shape == (1, 4)


def _tamper(**changes) -> dict:
    payload = _good_payload()
    for dotted, value in changes.items():
        holder, key = payload, dotted
        if "__" in dotted:
            outer, key = dotted.split("__")
            holder = payload[outer]
        holder[key] = value
    return payload


@pytest.mark.parametrize("payload, words", [
    (_tamper(hyper__bogus=1), "takes no hyperparameter ['bogus']"),          # TypeError before
    (_tamper(hyper__k=7), "k must be an integer in [4, 4]"),                  # IndexError before
    (_tamper(hyper__n="256"), "n must be an integer"),
    (_tamper(hyper__sigma=float("nan")), "sigma must be a number"),
    (_tamper(hyper__d=200), "d must be an integer in [1, 128]"),
    (_tamper(hyper=[1, 2]), "hyper is a list"),
    (_tamper(model_name="navhd-xl"), "unknown model"),
    (_tamper(layout=ring_layout(6).to_dict()), "the layout has 6 sensors"),
    (_tamper(layout={"sensors": "x"}), "invalid sensor layout"),
    (_tamper(extra=[1]), "extra is a list"),
], ids=["extra-key", "k7", "n-str", "sigma-nan", "d200", "hyper-list", "name", "layout-6",
        "layout-junk", "extra-list"])
def test_bad_fields_are_named(payload, words):
    with pytest.raises(CheckpointError) as err:
        checkpoint_from_bytes(_wrap(payload))
    assert words in str(err.value)


def test_lists_instead_of_tensors_are_refused():  # AttributeError before
    payload = _good_payload()
    payload["state_dict"] = {k: v.tolist() for k, v in payload["state_dict"].items()}
    with pytest.raises(CheckpointError, match="not a tensor"):
        checkpoint_from_bytes(_wrap(payload))


def test_non_finite_weights_are_refused():
    payload = _good_payload()
    payload["state_dict"]["C"][0, 0] = float("inf")
    with pytest.raises(CheckpointError, match="NaN or infinite"):
        checkpoint_from_bytes(_wrap(payload))


def test_a_small_file_declaring_a_huge_model_allocates_nothing_and_is_fast():
    payload = _good_payload()
    payload["hyper"]["n"] = 20_000_000  # ~2 GB of B if built
    data = _wrap(payload)
    tracemalloc.start()
    t0 = time.perf_counter()
    with pytest.raises(CheckpointError, match=r"n must be an integer in \[1, 100000\]"):
        checkpoint_from_bytes(data)
    elapsed = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert elapsed < 0.5 and peak < 5_000_000, (elapsed, peak)
    # within the bound but not what the tensors say: refused on shapes, nothing built
    payload["hyper"]["n"] = 100_000
    with pytest.raises(CheckpointError, match="shape mismatch for 'B'"):
        checkpoint_from_bytes(_wrap(payload))


def test_a_model_for_another_robot_is_refused_when_the_caller_says_how_many_sensors_it_has():
    with pytest.raises(CheckpointError, match="takes 8 sensors, this robot has 6"):
        checkpoint_from_bytes(_wrap(_good_payload()), expect_d=6)


def test_a_saved_checkpoint_is_readable_by_others_like_any_file(tmp_path):
    model = build("navhd")
    path = tmp_path / "model.pt"
    old = os.umask(0o022)
    try:
        save_checkpoint(path, model_name="navhd", hyper=model.hyper, layout=default_layout(),
                        model=model)
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644


def test_every_registry_model_round_trips_through_validation():
    from navhd.models import MODELS

    for name in MODELS:
        torch.manual_seed(0)
        model = build(name)
        data = checkpoint_to_bytes(model_name=name, hyper=model.hyper,
                                   layout=default_layout(), model=model)
        checkpoint_from_bytes(data, expect_d=8).build_model()


@pytest.mark.parametrize("name, hyper", [
    ("navhd", {"n": 64, "d": 5}), ("navhd-perm", {"history": 2}), ("navhd-notrig", {}),
    ("reacthd", {"n": 100}), ("ldc", {"value_hidden": 7}), ("ldc-bin", {"value_hidden": 7}),
    ("onlinehd", {"n": 50}),
    ("dnn", {"hidden": (16, 8)}), ("dnn-qual", {}),
])
def test_expected_shapes_are_what_a_real_build_has(name, hyper):
    from navhd.models import MODELS
    from navhd.models.limits import check_hyper, expected_shapes

    cls, defaults = MODELS[name]
    real = {k: tuple(v.shape) for k, v in build(name, **hyper).state_dict().items()}
    assert expected_shapes(cls, check_hyper(cls, defaults, hyper)) == real
