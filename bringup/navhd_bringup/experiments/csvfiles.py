"""An experiment's CSVs (schema.py), rebuilt from its units' files on disk.

Called after every unit that ends, so a partial grid is already reportable. Each file is
rewritten whole and atomically, rows sorted by their keys (numbers as numbers): the same files
on disk give the same bytes, whatever order the runs finished in.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from navhd_bringup.experiments import schema
from navhd_bringup.experiments.runs import read_json, read_rows, write_atomic, write_csv
from navhd_bringup.experiments.units import (
    DatasetUnit,
    DqnUnit,
    FirmwareBenchUnit,
    ImitationUnit,
    TestUnit,
    Unit,
    display_path,
)


def _keys(unit: DqnUnit | ImitationUnit) -> dict[str, Any]:
    return {"experiment": unit.experiment, "run": unit.run, "model": unit.model,
            "seed": unit.seed, "sensors": unit.sensors}


def _num(text: Any) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return float("inf")


def curves_rows(units: list[Unit]) -> list[dict[str, Any]]:
    rows = []
    for u in units:
        if isinstance(u, DqnUnit):
            for r in read_rows(u.metrics):
                rows.append({**r, **_keys(u), "profile": u.spec_stage.profile})
    return sorted(rows, key=lambda r: (r["model"], r["sensors"], r["seed"], _num(r["episode"])))


def episodes_rows(units: list[Unit]) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for u in units:
        if isinstance(u, TestUnit):
            rows += read_rows(u.out, schema.EPISODES_COLUMNS)
    return sorted(rows, key=lambda r: (r["eval_profile"], r["policy"], r["model"],
                                       _num(r["sensors"]), _num(r["seed"]), _num(r["episode"])))


def imitation_rows(units: list[Unit]) -> list[dict[str, Any]]:
    rows = []
    for u in units:
        if not isinstance(u, ImitationUnit) or u.needs_work() is not None:
            continue
        result = read_json(u.dir / "result.json")
        cfg = yaml.safe_load((u.dir / "config.yaml").read_text())
        metrics = read_rows(u.dir / "metrics.csv")
        best = [r for r in metrics if r.get("epoch") == str(result.get("best_epoch"))]
        data = Path(cfg["data"][0])
        rows.append({**_keys(u), "dataset": f"{u.dataset.dir.name}/{data.name}",
                     "pairs": cfg.get("pairs", ""), "epochs": result.get("epochs", ""),
                     "train_acc": result.get("train_acc", ""),
                     "val_acc": best[0]["val_acc"] if best else "",
                     "test_acc": result.get("test_acc", ""),
                     "wall_s": best_wall(metrics)})
    return sorted(rows, key=lambda r: (r["model"], r["sensors"], r["seed"]))


def best_wall(metrics: list[dict[str, str]]) -> float | str:
    walls = [_num(r.get("wall_s")) for r in metrics if r.get("wall_s")]
    return max(walls) if walls else ""


def firmware_rows(units: list[Unit]) -> list[dict[str, Any]]:
    rows = []
    for u in units:
        if not isinstance(u, FirmwareBenchUnit):
            continue
        bench = read_json(u.out)
        paper = bench.get("paper_table_iv", {})
        for model in u.spec_stage.models:
            m = bench.get("models", {}).get(model)
            if m is None:
                continue
            p = paper.get(model, ["", "", ""])
            rows.append({"model": model, "flash_bytes": m["flash"], "ram_bytes": m["ram"],
                         "stack_bytes": m["stack_static"],
                         "instructions": m["instructions_mean"],
                         "cycles": m["cycles_estimate"], "energy_uj": m["energy_uj"],
                         "paper_memory_kb": p[0], "paper_cycles_k": p[1],
                         "paper_energy_mj": p[2]})
    return sorted(rows, key=lambda r: r["model"])


def runs_rows(units: list[Unit]) -> list[dict[str, Any]]:
    rows = []
    for u in units:
        book = u.book()
        rows.append({"experiment": u.experiment, "run": u.run, "stage": u.stage,
                     "status": u.status(), "wall_s": round(float(book.get("wall_s", 0.0)), 1),
                     "command": " && ".join(book.get("commands", []))})
    return sorted(rows, key=lambda r: (r["stage"], r["run"]))


_FILES = [
    (DqnUnit, schema.CURVES, schema.CURVES_COLUMNS, curves_rows),
    (TestUnit, schema.EPISODES, schema.EPISODES_COLUMNS, episodes_rows),
    (ImitationUnit, schema.IMITATION, schema.IMITATION_COLUMNS, imitation_rows),
    (FirmwareBenchUnit, schema.FIRMWARE, schema.FIRMWARE_COLUMNS, firmware_rows),
]


def write_tables(experiment_dir: Path, units: list[Unit], spec_text: str | None = None) -> None:
    """The CSVs of the stage kinds this experiment has, and runs.csv; `spec_text` (the YAML the
    pass ran) goes to spec.yaml beside them."""
    for kind, name, columns, rows_of in _FILES:
        if any(isinstance(u, kind) for u in units):
            write_csv(experiment_dir / name, columns, rows_of(units))
    bookkept = [u for u in units if not isinstance(u, DatasetUnit) or u.book_path.exists()]
    write_csv(experiment_dir / schema.RUNS, schema.RUNS_COLUMNS, runs_rows(bookkept))
    if spec_text is not None:
        write_atomic(experiment_dir / "spec.yaml", spec_text)


__all__ = ["display_path", "write_tables"]
