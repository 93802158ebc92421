"""Where an experiment's files live, and reading them back without trusting a half-written one.

results/<experiment>/
    curves.csv episodes.csv imitation.csv firmware.csv runs.csv   (schema.py; rewritten whole)
    spec.yaml                  the spec this pass ran, as loaded
    runs/<run>/                a `navhd train` folder (config.yaml, metrics.csv, model.pt, tb/)
        runner.json            the runner's bookkeeping: commands, wall time, how it ended
    tests/<stage>/<run>.csv    one test stage's episodes of one run (+ <run>.json bookkeeping)
    data/                      the user-play datasets (imitation stages)
    firmware_bench.json        bench/bench_firmware.py's results, copied (Table IV)
"""
from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import Any


def write_atomic(path: Path, text: str) -> None:
    """Whole or not at all: a reader (or a kill) never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with tmp.open("w", newline="") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(path)


def write_csv(path: Path, columns: list[str], rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({c: _cell(row.get(c, "")) for c in columns})
    write_atomic(path, buf.getvalue())


def _cell(value: Any) -> Any:
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, float):
        return repr(round(value, 6))
    return value


def read_rows(path: Path, columns: list[str] | None = None) -> list[dict[str, str]]:
    """The complete rows of a CSV: a last line without its newline (a kill, or a writer still
    at work) is dropped. A header other than `columns` is an error (a schema change)."""
    if not path.exists():
        return []
    text = path.read_text()
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    reader = csv.DictReader(io.StringIO(text, newline=""))
    if columns is not None and reader.fieldnames is not None \
            and list(reader.fieldnames) != columns:
        raise ValueError(f"{path}: columns {reader.fieldnames}, expected {columns}")
    return [r for r in reader if None not in r.values()]


def last_episode(metrics: Path) -> int | None:
    """The episode of the last complete row of a run's metrics.csv (None: no rows)."""
    rows = read_rows(metrics)
    return int(rows[-1]["episode"]) if rows else None


def read_json(path: Path) -> dict[str, Any]:
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def write_json(path: Path, data: dict[str, Any]) -> None:
    write_atomic(path, json.dumps(data, indent=2, sort_keys=True) + "\n")
