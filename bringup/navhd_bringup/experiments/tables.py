"""Reading the experiment CSVs (`schema`) back, typed, with errors that name the file and line.

A file whose header is not exactly the schema's columns is refused: the report would otherwise
read the wrong column without noticing. Empty numeric cells (a run not timed yet) read as NaN.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from navhd_bringup.experiments import schema

Row = dict[str, Any]

_TEXT = {"experiment", "run", "model", "profile", "train_profile", "eval_profile", "policy",
         "dataset", "stage", "status", "command"}
_FLAGS = {"collision"}


def _flag(text: str) -> bool:
    low = text.strip().lower()
    if low in ("1", "true", "yes"):
        return True
    if low in ("0", "false", "no"):
        return False
    raise ValueError(f"{text!r} is not a flag (1/0, true/false)")


def _number(text: str) -> float:
    if text.strip() == "":
        return math.nan
    return float(text)


def read_rows(path: Path, columns: list[str]) -> list[Row]:
    """The rows of one schema CSV, numbers as float, flags as bool, the rest as str.

    Raises ValueError (naming the file, and the line for a bad cell) on a header that differs
    from `columns`, a row of the wrong length, or a cell that does not parse.
    """
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header != columns:
            raise ValueError(f"{path}: header {header} is not the schema's columns {columns}")
        rows: list[Row] = []
        for lineno, record in enumerate(reader, start=2):
            if not record:
                continue
            if len(record) != len(columns):
                raise ValueError(f"{path}:{lineno}: {len(record)} fields, expected {len(columns)}")
            row: Row = {}
            for name, cell in zip(columns, record, strict=True):
                try:
                    if name in _TEXT:
                        row[name] = cell
                    elif name in _FLAGS:
                        row[name] = _flag(cell)
                    else:
                        row[name] = _number(cell)
                except ValueError as exc:
                    raise ValueError(f"{path}:{lineno}: column {name}: {exc}") from None
            rows.append(row)
    return rows


# file name -> its columns
FILES = {
    schema.CURVES: schema.CURVES_COLUMNS,
    schema.EPISODES: schema.EPISODES_COLUMNS,
    schema.IMITATION: schema.IMITATION_COLUMNS,
    schema.FIRMWARE: schema.FIRMWARE_COLUMNS,
    schema.RUNS: schema.RUNS_COLUMNS,
}


def read_experiment(directory: Path) -> dict[str, list[Row]]:
    """Every schema CSV present in results/<exp>/, by file name (absent files are left out)."""
    return {name: read_rows(directory / name, columns)
            for name, columns in FILES.items() if (directory / name).is_file()}
