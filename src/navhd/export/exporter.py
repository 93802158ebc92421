"""`navhd export`: a trained NavHD checkpoint to the firmware's blob and C header, with a report of
how often the fixed-point model picks the same action as the float one.

Held-out observations come from the simulator (the float policy drives, with some random actions
so the robot also sees near-collisions), as REP 117 ranges in metres: the float side normalizes
them like navhd_sim, the fixed side like the firmware (mm, then Q15), so the agreement covers the
input quantization too.
"""
from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from navhd.export.fixed_point import (
    FixedPointNavHD,
    float_scores,
    infer,
    observe_q15,
    quantize_navhd,
    to_blob,
)

AGREEMENT_TARGET = 0.99
HEADER_NAME = "navhd_model_blob.h"
BLOB_NAME = "navhd_model.bin"


@dataclass
class ExportReport:
    """What `navhd export` wrote and measured."""

    model_name: str
    model_version: int
    n: int
    d: int
    k: int
    blob_bytes: int
    blob_crc32: int  # the CRC inside the blob (of all bytes before it): identifies the model
    observations: int
    agreement: float
    agreement_on_clear_margin: float
    max_score_error: float
    disagreement_max_float_margin: float  # float top-2 gap of the closest call they differ on
    header: str
    blob: str
    early_exit: dict | None = None  # the rule, checkpoints and what it did (early_exit.py)

    @property
    def meets_target(self) -> bool:
        return self.agreement >= AGREEMENT_TARGET


def max_ranges_from_layout(layout: dict | None, d: int) -> np.ndarray:
    """Each sensor's max_range (m) from a checkpoint's layout dict; the default layout if none."""
    if layout is None:
        from navhd.layout import default_layout

        layout = default_layout().to_dict()
    sensors = layout.get("sensors") if isinstance(layout, dict) else None
    if not isinstance(sensors, list) or len(sensors) != d:
        raise ValueError(f"checkpoint layout does not describe {d} sensors")
    out = np.array([float(s["max_range"]) for s in sensors])
    if not np.all(np.isfinite(out)) or np.any(out <= 0):
        raise ValueError(f"layout max_range must be positive and finite, got {out}")
    return out


def navhd_parameters(model: torch.nn.Module) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """B [n, d], b [n], C [k, n] of a `navhd` model as float64 arrays."""
    state = model.state_dict()
    try:
        return tuple(state[key].detach().cpu().double().numpy() for key in ("B", "b", "C"))
    except KeyError as exc:
        raise ValueError(f"not a NavHD model: no parameter {exc}") from exc


# (model, layout dict or None, count, seed) -> REP 117 range frames [count, d] in metres: where
# the calibration and held-out frames come from (the simulator's rollouts of the float policy,
# `navhd_sim.rollouts.simulated_ranges`, for `navhd export`; recorded frames work as well).
FrameSource = Callable[[torch.nn.Module, "dict | None", int, int], np.ndarray]


def agreement(model: torch.nn.Module, fixed: FixedPointNavHD, ranges_m: np.ndarray,
              max_range: np.ndarray) -> tuple[float, float, float, float]:
    """(agreement, agreement where the float top-2 margin exceeds 1% of the score range,
    max |float score - fixed score|, the largest float top-2 margin among the frames where
    they disagree) over frames [N, d]. Scores are compared centred (minus their mean over
    actions), as the firmware reports them."""
    from navhd.layout import normalize

    obs = np.nan_to_num(normalize(ranges_m, max_range), nan=0.0)
    with torch.no_grad():
        float_s = model(torch.from_numpy(obs).float()).double().numpy()
    scores, actions = infer(fixed, observe_q15(ranges_m, fixed))
    fixed_s = float_scores(fixed, scores).astype(np.float64)
    float_c = float_s - float_s.mean(axis=1, keepdims=True)
    same = actions == float_s.argmax(axis=1)
    top2 = np.sort(float_s, axis=1)[:, -2:]
    spread = float(np.ptp(float_s)) or 1.0
    clear = (top2[:, 1] - top2[:, 0]) > 0.01 * spread
    clear_rate = float(same[clear].mean()) if clear.any() else 1.0
    margin = top2[:, 1] - top2[:, 0]
    worst_gap = float(margin[~same].max()) if (~same).any() else 0.0
    return (float(same.mean()), clear_rate, float(np.max(np.abs(float_c - fixed_s))),
            worst_gap)


def c_header(blob: bytes, fixed: FixedPointNavHD, source: str) -> str:
    """The blob as a C array to link in (navhd_model_parse reads it in place from flash)."""
    rows = [
        "    " + ", ".join(f"0x{b:02X}" for b in blob[i : i + 16]) + ","
        for i in range(0, len(blob), 16)
    ]
    return "\n".join([
        f"/* NavHD fixed-point model, written by `navhd export` from {source}. Do not edit.",
        f" * model_version {fixed.version}, n={fixed.n} d={fixed.d} k={fixed.k}, "
        f"shift {fixed.shift}, {len(blob)} bytes. Layout: firmware/include/navhd/model.h. */",
        "#ifndef NAVHD_MODEL_BLOB_H",
        "#define NAVHD_MODEL_BLOB_H",
        "#include <stdint.h>",
        "",
        f"#define NAVHD_MODEL_BLOB_VERSION {fixed.version}u",
        f"static const uint8_t navhd_model_blob[{len(blob)}] __attribute__((aligned(4))) = {{",
        *rows,
        "};",
        "",
        "#endif",
        "",
    ])


def plain_model(model: torch.nn.Module) -> torch.nn.Module:
    """A shaped NavHD (an envelope option on, docs/EARLY_TERMINATION.md) folded into the plain
    one with the same scores (`NavHD.folded`): the blob holds the C the scores use."""
    from navhd.models.navhd import NavHD

    return model.folded() if isinstance(model, NavHD) and model.shaped else model


def export_model(model: torch.nn.Module, model_name: str, layout: dict | None, out_dir: Path,
                 version: int, source: str, *, frames: FrameSource, observations: int = 4000,
                 seed: int = 0, early_exit: str = "none",
                 checkpoints: tuple[int, ...] | None = None) -> ExportReport:
    """Quantize a float NavHD, write header + blob + report.json into out_dir; `frames` gives
    the range frames to calibrate on and to measure agreement on (different seeds).

    early_exit: "none" (format 2, the full path), "exact" or "stat" (format 3: the rule's
    thresholds fitted on the calibration frames, `navhd.export.early_exit`); checkpoints: the
    dimensions to test at, or None for the cheapest set on the calibration frames. The report's
    early_exit gives both rules on the held-out frames (the one not written beside)."""
    if model_name != "navhd":
        raise ValueError(f"the firmware runs NavHD models; {model_name!r} cannot be exported")
    model = plain_model(model.eval())
    B, b, C = navhd_parameters(model)
    max_range = max_ranges_from_layout(layout, B.shape[1])
    # calibration and held-out frames come from different rollouts (seeds)
    calib = frames(model, layout, observations, seed + 7919)
    probe = quantize_navhd(B, b, C, max_range, version=version)
    calib_q15 = observe_q15(calib, probe)
    ranges = frames(model, layout, observations, seed)
    ee_report: dict[str, object] | None = None
    if early_exit == "none":
        fixed = quantize_navhd(B, b, C, max_range, version=version, calibration_q15=calib_q15)
    else:
        from navhd.export import early_exit as ee

        held_q15 = observe_q15(ranges, probe)
        ee_report = {}
        for rule in ("exact", "stat"):
            def quantize(dims: tuple[int, ...], feedback: str = ee.FEEDBACK[rule]):
                return quantize_navhd(B, b, C, max_range, version=version,
                                      calibration_q15=calib_q15, checkpoints=dims,
                                      feedback=feedback)

            plan = ee.fit(quantize, calib_q15, rule, checkpoints)
            ee_report[rule] = {"checkpoints": list(plan.dims), "z": plan.z,
                               "feedback": ee.FEEDBACK[rule], "calibration": plan.calibration,
                               "held_out": ee.measure(plan.model, held_q15),
                               "float_agreement": agreement(model, plan.model, ranges,
                                                            max_range)[0]}
            if rule == early_exit:
                fixed = plan.model
        ee_report["rule"] = early_exit
    blob = to_blob(fixed)
    agree, agree_clear, err, worst_gap = agreement(model, fixed, ranges, max_range)
    out_dir.mkdir(parents=True, exist_ok=True)
    header_path = out_dir / HEADER_NAME
    blob_path = out_dir / BLOB_NAME
    header_path.write_text(c_header(blob, fixed, source))
    blob_path.write_bytes(blob)
    import zlib

    report = ExportReport(
        model_name=model_name, model_version=version, n=fixed.n, d=fixed.d, k=fixed.k,
        blob_bytes=len(blob), blob_crc32=zlib.crc32(blob[:-4]), observations=len(ranges),
        agreement=agree, agreement_on_clear_margin=agree_clear,
        max_score_error=err if math.isfinite(err) else -1.0,
        disagreement_max_float_margin=worst_gap,
        header=str(header_path), blob=str(blob_path), early_exit=ee_report,
    )
    (out_dir / "export_report.json").write_text(json.dumps(asdict(report), indent=2) + "\n")
    return report


def export_checkpoint(model_path: str | Path, out_dir: str | Path, version: int | None = None,
                      *, frames: FrameSource, observations: int = 4000, seed: int = 0,
                      early_exit: str = "none",
                      checkpoints: tuple[int, ...] | None = None) -> ExportReport:
    """Load a checkpoint (navhd.checkpoint) and export it; see `export_model`.

    Args:
        model_path: DIR/model.pt written by `navhd train` or `save_checkpoint`.
        out_dir: where navhd_model_blob.h, navhd_model.bin and export_report.json go.
        version: model_version for the blob; default the checkpoint's (trainer_state or extra
            'model_version'), else 1.
        early_exit, checkpoints: as `export_model`.
    """
    from navhd.checkpoint import load_checkpoint

    ckpt = load_checkpoint(model_path)
    model = ckpt.build_model()
    if version is None:
        for holder in (ckpt.extra or {}, ckpt.trainer_state or {}):
            if isinstance(holder.get("model_version"), int):
                version = holder["model_version"]
                break
        else:
            version = 1
    return export_model(model, ckpt.model_name, ckpt.layout, Path(out_dir), int(version),
                        source=Path(model_path).as_posix(), frames=frames,
                        observations=observations, seed=seed, early_exit=early_exit,
                        checkpoints=checkpoints)
