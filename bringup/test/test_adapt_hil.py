"""adapt_hil on the reference board (the firmware's learner rules in Python, bit for bit; the
firmware board's own tests run it under QEMU): each teacher labels, the labels change C, and a
run is a function of its seeds."""
from __future__ import annotations

import pytest
from navhd_bringup.experiments import adapt_hil
from navhd_bringup.experiments.adapt_settings import Settings
from navhd_bringup.qemu import shipped_blob

from navhd.export import adapt

IMITATION_ONLY = Settings(mode=adapt.IMITATION, rate=adapt.DEFAULT_RATE,
                          max_step=adapt.DEFAULT_MAX_STEP, close_mm=adapt.DEFAULT_CLOSE_MM,
                          rollback_below_q8=-32000)
MINUTES = 0.2  # 60 frames of robot time


def _timeless(row: dict) -> dict:
    return {k: v for k, v in row.items() if k != "learn_s"}


def _run(teacher: str | None) -> dict:
    board = adapt_hil.ReferenceBoard(shipped_blob())
    return adapt_hil.run(board, IMITATION_ONLY, MINUTES, seeds=[0], trials=2, eval_seed=123,
                         teacher=teacher)


@pytest.mark.parametrize("teacher", adapt_hil.TEACHERS)
def test_a_teachers_labels_change_c_and_the_run_repeats(teacher):
    first = _run(teacher)
    row = first["rows"][0]
    assert first["teacher"] == teacher and first["imitation"]
    assert row["frames"] == 60 and row["labels"] > 0
    assert row["updates"] == row["labels"] and row["refused"] == 0
    assert row["c_changed"] > 0
    again = _run(teacher)
    # seeded: the same labels, updates and episodes (the wall time aside)
    assert [_timeless(r) for r in again["rows"]] == [_timeless(r) for r in first["rows"]]


def test_without_a_teacher_imitation_learns_nothing():
    row = _run(None)["rows"][0]
    assert row["labels"] == 0 and row["updates"] == 0 and row["c_changed"] == 0
    assert row["zero_shot"] == row["adapted"]


def test_an_unknown_teacher_is_refused():
    with pytest.raises(ValueError, match="teacher must be one of"):
        adapt_hil.teacher_for("teleop", env=None, seed=0)
