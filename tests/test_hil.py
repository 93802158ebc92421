"""Hardware in the loop (navhd_bringup.experiments.hil): the REAL firmware image under QEMU
drives simulated episodes of the shipped model, frame by frame over the serial link.

One QEMU boot serves the module (`hil`); the tests that break QEMU boot their own.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

pytestmark = [pytest.mark.firmware, pytest.mark.slow]

SHIPPED = Path(__file__).resolve().parents[1] / "models" / "navhd_dqn" / "model.pt"
EPISODES = 3
SEED = 123  # `navhd eval --seed` of the README's figures


@pytest.fixture(scope="module")
def image() -> Path:
    from qemu_board import qemu_image

    return qemu_image()


@pytest.fixture(scope="module")
def hil(image) -> Iterator:
    from navhd_bringup.experiments.hil import FirmwareLoop

    with FirmwareLoop(image) as loop:
        yield loop


@pytest.fixture(scope="module")
def runs(hil) -> dict:
    """profile -> (the firmware's HilResult, the float policy's paired episodes)."""
    from navhd_bringup.experiments.hil import float_episodes

    return {
        profile: (hil.run(SHIPPED, profile, EPISODES, SEED),
                  float_episodes(SHIPPED, profile, EPISODES, SEED))
        for profile in ("nominal", "field")
    }


@pytest.mark.parametrize("profile", ["nominal", "field"])
def test_every_step_is_the_firmwares_bit_exact_decision(runs, profile):
    result, _float = runs[profile]
    assert len(result.episodes) == EPISODES
    # one firmware answer per step of every reported episode, nothing else
    assert result.frames == sum(s.length for s in result.episodes) == result.firmware_actions.size
    assert result.reference_mismatches == 0  # the Python integer reference, bit for bit
    assert result.failsafe_stops == 0  # the simulator sends no NaN
    assert result.agreement >= 0.95, result.summary()
    assert result.latency_p50_ms <= result.latency_p99_ms <= result.latency_max_ms
    assert 0 < result.latency_p50_ms < 100


def _diverged_at(fw, flt) -> float:
    """The first step at which the two runs' episode ends differ (inf: never). The vector env
    draws every world's randomness from one generator, fixed-size per step but for resets, so
    an episode's course depends on the others only once their reset steps differ."""
    ends = [min(a.length, b.length) for a, b in zip(fw, flt, strict=True) if a.length != b.length]
    return min(ends, default=float("inf"))


def test_firmware_episodes_pair_with_the_float_ones(runs):
    """Same starts (same env seed): an episode the firmware decided exactly as the float policy
    did is the float one, to the millimetre, while the worlds' randomness is shared alike;
    the rest (a disagreement can turn a near miss into a collision) is reported, not bounded."""
    exact = 0
    for profile, (result, float_stats) in runs.items():
        limit = _diverged_at(result.episodes, float_stats)
        for i, (fw, flt) in enumerate(zip(result.episodes, float_stats, strict=True)):
            assert fw.distance > 0 and flt.distance > 0
            if result.episode_agreement[i] == 1.0 and flt.length <= limit:
                assert fw == pytest.approx(flt, abs=1e-6), (profile, i)
                exact += 1
    # at least one episode must be checked to the millimetre; how many depends on the model
    # (seed 123: the paper-recipe model had 1 in nominal and 3 in field, the robust one 1)
    assert exact >= 1


def test_the_same_checkpoint_is_exported_and_uploaded_once(hil, runs):
    nominal, field = runs["nominal"][0], runs["field"][0]
    assert nominal.model_version == field.model_version
    assert field.upload_s == 0.0 < nominal.upload_s  # the firmware ran it already
    assert nominal.export.agreement >= 0.99


def test_a_non_navhd_checkpoint_is_refused_before_qemu(hil, tmp_path):
    import torch
    from navhd_bringup.experiments.hil import UnsupportedModel, firmware_episodes

    from navhd.checkpoint import save_checkpoint
    from navhd.layout import default_layout
    from navhd.models import build

    torch.manual_seed(0)
    for name in ("dnn", "reacthd"):
        model = build(name, d=8)
        path = tmp_path / f"{name}.pt"
        save_checkpoint(path, model_name=name, hyper=model.hyper, layout=default_layout(),
                        model=model)
        with pytest.raises(UnsupportedModel, match=f"'{name}' model.*only 'navhd'"):
            firmware_episodes(path, "nominal", 2, SEED)
        with pytest.raises(UnsupportedModel):
            hil.run(path, "nominal", 2, SEED)
    assert hil.qemu.alive()  # a refusal leaves the loop usable


def _after_frames(loop, frames: int, then) -> threading.Thread:
    """Call `then()` once `loop` has sent `frames` frames (waits on the count, 30 s at most)."""
    done = threading.Event()

    def watch() -> None:
        for _ in range(3000):
            if loop._frame_no >= frames:
                then()
                return
            done.wait(0.01)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def test_qemu_killed_mid_run_is_a_clear_error(image):
    from navhd_bringup.experiments.hil import FirmwareLoop, FirmwareLoopError

    with FirmwareLoop(image, export_observations=200) as loop:
        watcher = _after_frames(loop, 30, lambda: loop.qemu.proc.kill())
        dead = r"link (went|is) down.*QEMU exited with status -9"
        with pytest.raises(FirmwareLoopError, match=dead):
            loop.run(SHIPPED, "nominal", 2, SEED)
        watcher.join(5)
        assert loop._frame_no >= 30
        with pytest.raises(FirmwareLoopError, match="closed"):
            loop.run(SHIPPED, "nominal", 2, SEED)  # no silent recovery either


def test_a_frozen_firmware_times_out_clearly(image):
    from navhd_bringup.experiments.hil import FirmwareLoop, FirmwareLoopError

    with FirmwareLoop(image, export_observations=200, answer_timeout=1.0) as loop:
        pid = loop.qemu.proc.pid
        watcher = _after_frames(loop, 30, lambda: os.kill(pid, signal.SIGSTOP))
        try:
            with pytest.raises(FirmwareLoopError, match=r"no Action for frame \d+ within 1.0 s"):
                loop.run(SHIPPED, "nominal", 2, SEED)
        finally:
            watcher.join(5)
            if loop.qemu.alive():
                os.kill(pid, signal.SIGCONT)


def test_navhd_eval_firmware_plays_the_same_episodes_as_the_loop(runs, capsys):
    """`navhd eval --model M --firmware`: the README's firmware-in-the-loop figure, one JSON
    line; its episodes are the loop's own (same seed, lockstep: the same decisions)."""
    import json

    from navhd_bringup.cli import main

    assert main(["eval", "--model", str(SHIPPED), "--firmware", "--episodes", str(EPISODES),
                 "--seed", str(SEED)]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    loop = runs["nominal"][0]
    assert out["policy"] == "firmware" and out["episodes"] == EPISODES
    assert out["distance_mean"] == pytest.approx(
        sum(e.distance for e in loop.episodes) / EPISODES, abs=1e-9)
    assert out["reference_mismatches"] == 0 and out["agreement_with_float"] >= 0.95


def test_navhd_eval_firmware_refuses_what_it_cannot_run(tmp_path, capsys):
    from navhd_bringup.cli import main

    assert main(["eval", "--policy", "random", "--firmware"]) == 2
    assert "--firmware runs a --model" in capsys.readouterr().err
    bad = tmp_path / "model.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["eval", "--model", str(bad), "--firmware"]) == 2
    assert "navhd eval:" in capsys.readouterr().err


EARLY_EXIT = SHIPPED.parents[1] / "navhd_early_exit" / "model.pt"


def test_the_early_exit_model_drives_with_the_firmware_stopping_early(image, capsys):
    """`navhd eval --firmware --early-exit stat`: the blob on board is format 3 (the firmware
    stops at its checkpoint), every step is the reference's early decision (infer_early), and
    most decisions stop before the last dimension."""
    import json

    import numpy as np
    from navhd_bringup.cli import main
    from navhd_bringup.experiments.hil import FirmwareLoop

    from navhd.export.fixed_point import from_blob, infer_early, observe_q15

    with FirmwareLoop(image, early_exit="stat") as loop:
        result = loop.run(EARLY_EXIT, "field", EPISODES, SEED)
        (_, blob, _), = loop._exports.values()
    model = from_blob(blob)
    assert model.early_exit is not None
    assert result.reference_mismatches == 0 and result.failsafe_stops == 0
    assert result.agreement >= 0.95, result.summary()
    _, _, dims = infer_early(model, observe_q15(result.ranges, model))
    assert (dims < model.n).mean() > 0.5
    assert main(["eval", "--model", str(EARLY_EXIT), "--firmware", "--early-exit", "stat",
                 "--profile", "field", "--episodes", str(EPISODES), "--seed", str(SEED)]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["early_exit"] == "stat"
    assert out["distance_mean"] == pytest.approx(
        float(np.mean([e.distance for e in result.episodes])), abs=1e-9)
    assert main(["eval", "--model", str(EARLY_EXIT), "--early-exit", "stat"]) == 2
    assert "--early-exit is for --firmware" in capsys.readouterr().err
