"""Golden inference vectors: a seeded model, inputs, and the reference's exact integer scores.

Written to firmware/test/golden/infer_vectors.h by `python -m navhd.export.tables`; the C host
tests (portable and SMLAD paths) must reproduce every score bit for bit.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from navhd.export.fixed_point import (
    RULE_STAT,
    EarlyExit,
    FixedPointNavHD,
    infer,
    infer_early,
    normalize_q15,
    quantize_navhd,
    ranges_to_mm,
    to_blob,
)

REPO = Path(__file__).resolve().parents[3]
INFER_VECTORS_H = REPO / "firmware" / "test" / "golden" / "infer_vectors.h"
SEED = 20240611


def random_float_navhd(rng: np.random.Generator, n: int, d: int, k: int,
                       sigma: float = 2.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parameters distributed like a NavHD at initialization (B ~ N(0, sigma^2), b ~ U[0, 2pi],
    C ~ U(-1/sqrt(n), 1/sqrt(n)), Kaiming-uniform with a = sqrt(5))."""
    B = rng.normal(0.0, sigma, size=(n, d))
    b = rng.uniform(0.0, 2 * math.pi, size=n)
    C = rng.uniform(-1.0, 1.0, size=(k, n)) / math.sqrt(n)
    return B, b, C


def golden_models() -> list[tuple[str, FixedPointNavHD, np.ndarray]]:
    """(name, model, inputs [N, d] int16) for the shipped shape and a generic one."""
    rng = np.random.default_rng(SEED)
    out = []
    for name, (n, d, k), count in (("shipped", (256, 8, 4), 48), ("generic", (64, 4, 3), 16)):
        B, b, C = random_float_navhd(rng, n, d, k)
        # dimensions of unequal weight, as after training, so the fine part of C is large
        C = C * np.geomspace(0.05, 1.0, n)[rng.permutation(n)]
        model = quantize_navhd(B, b, C, np.full(d, 4.0), version=100 + n)
        s = rng.integers(0, 32768, size=(count, d)).astype(np.int16)
        s[0] = 0
        s[1] = 32767
        out.append((name, model, s))
    return out


def early_models() -> list[tuple[str, FixedPointNavHD, np.ndarray]]:
    """(name, model, inputs) with early-exit sections: a faded C (the differences between
    actions decay like exp(-j / 16), as a shaped model's) at the shipped shape and a generic
    one, quantized in the model's order. Each checkpoint's thresholds are one value, a quantile
    of the inputs' top-2 margins of the partial scores there, so the vectors hold stops at each
    checkpoint and full sums."""
    from navhd.export.early_exit import to_table
    from navhd.export.fixed_point import checkpoint_acc, partial_scores, sin_features

    rng = np.random.default_rng(SEED + 2)
    out = []
    for name, (n, d, k), dims, quantile, count in (
            ("early_shipped", (256, 8, 4), (32, 64), (0.5, 0.1), 64),
            ("early_generic", (64, 4, 3), (16, 24, 40), (0.4, 0.1, 0.1), 32)):
        B, b, C = random_float_navhd(rng, n, d, k)
        C = C * np.exp(-np.arange(n) / 16.0) + rng.normal(0, 0.01, size=(1, n))
        s = rng.integers(0, 32768, size=(count, d)).astype(np.int16)
        s[0], s[1] = 0, 32767
        model = quantize_navhd(B, b, C, np.full(d, 4.0), version=200 + n,
                               calibration_q15=rng.integers(0, 32768, size=(4 * n, d)),
                               checkpoints=dims, feedback="stretch")
        h = sin_features(model, s)
        tables = []
        for m, q in zip(dims, quantile, strict=True):
            p = np.sort(partial_scores(model, checkpoint_acc(model, h, m), m), axis=1)
            t = float(np.quantile(p[:, -1] - p[:, -2], q))
            tables.append(to_table(model, m, np.full((k, k), t)))
        model.early_exit = EarlyExit(RULE_STAT, np.array(dims), np.array(tables))
        out.append((name, model, s))
    return out


def range_vectors() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ranges (float32 m) covering REP 117 and rounding edges, their mm and Q15 (max 4 m)."""
    r = np.array([0.0, -0.0, 0.0004, 0.0005, 0.0015, 0.02, 1.0, 1.9995, 3.999, 4.0, 4.5, 65.4,
                  65.5, 1e30, math.inf, -math.inf, math.nan, -1.0, 2.0 / 3.0],
                 dtype=np.float32)
    mm = ranges_to_mm(r)
    return r, mm, normalize_q15(mm, np.full(r.shape, 4000))


def _arr(name: str, ctype: str, values) -> str:
    vals = [str(int(v)) for v in np.asarray(values).reshape(-1)]
    rows = ["    " + ", ".join(vals[i : i + 12]) + "," for i in range(0, len(vals), 12)]
    return f"static const {ctype} {name}[{len(vals)}] = {{\n" + "\n".join(rows) + "\n};"


def _model_vectors(name: str, model: FixedPointNavHD, s: np.ndarray, scores: np.ndarray,
                   actions: np.ndarray) -> list[str]:
    """A model's blob, inputs, scores and actions as C arrays golden_NAME_*."""
    blob = np.frombuffer(to_blob(model), dtype=np.uint8)
    up = name.upper()
    vals = [f"0x{v:02X}" for v in blob]
    return [f"#define GOLDEN_{up}_COUNT {len(s)}", f"#define GOLDEN_{up}_D {model.d}",
            f"#define GOLDEN_{up}_K {model.k}",
            f"static const uint8_t golden_{name}_blob[{blob.size}]"
            " __attribute__((aligned(4))) = {",
            *["    " + ", ".join(vals[i : i + 16]) + "," for i in range(0, len(vals), 16)],
            "};", _arr(f"golden_{name}_input", "int16_t", s),
            _arr(f"golden_{name}_scores", "int32_t", scores),
            _arr(f"golden_{name}_action", "uint8_t", actions)]


def infer_vectors_header() -> str:
    out = [
        "/* Golden inference vectors, generated by navhd.export.golden. Do not edit. */",
        "#ifndef NAVHD_GOLDEN_INFER_VECTORS_H",
        "#define NAVHD_GOLDEN_INFER_VECTORS_H",
        "#include <math.h>",
        "#include <stdint.h>",
        "",
    ]
    for name, model, s in golden_models():
        scores, actions = infer(model, s)
        out += _model_vectors(name, model, s, scores, actions)
        out.append("")
    for name, model, s in early_models():
        scores, actions, dims = infer_early(model, s)
        out += _model_vectors(name, model, s, scores, actions)
        out.append(_arr(f"golden_{name}_dims", "uint16_t", dims))
        # the same model's full path (what zero checkpoints would answer)
        full, full_actions = infer(model, s)
        out.append(_arr(f"golden_{name}_full_scores", "int32_t", full))
        out.append(_arr(f"golden_{name}_full_action", "uint8_t", full_actions))
        out.append("")
    r, mm, q = range_vectors()
    floats = ", ".join(
        "NAN" if math.isnan(x) else ("INFINITY" if x == math.inf else
                                     "-INFINITY" if x == -math.inf else f"{float(x).hex()}f")
        for x in r
    )
    out.append(f"#define GOLDEN_RANGE_COUNT {len(r)}")
    out.append(f"static const float golden_range_m[{len(r)}] = {{{floats}}};")
    out.append(_arr("golden_range_mm", "uint16_t", mm))
    out.append(_arr("golden_range_q15", "int16_t", q))
    out += ["", "#endif", ""]
    return "\n".join(out)


def generated_files() -> dict[Path, str]:
    from navhd.wire import vectors

    files = {INFER_VECTORS_H: infer_vectors_header(),
             BASELINE_VECTORS_H: baseline_vectors_header()}
    files.update(vectors.generated_files())
    return files


BASELINE_VECTORS_H = REPO / "firmware" / "test" / "golden" / "baseline_vectors.h"


def baseline_vectors_header() -> str:
    """Small DNN and ReactHD models with inputs and exact scores, for test_baselines.c."""
    from navhd.export.baselines import (
        dnn_c_source,
        dnn_infer,
        reacthd_c_source,
        reacthd_infer,
        seeded_baselines,
    )

    layers, react = seeded_baselines(seed=7, dnn_hidden=(16, 12), reacthd_n=64)
    rng = np.random.default_rng(SEED + 1)
    s = rng.integers(0, 32768, size=(24, 8)).astype(np.int16)
    s[0], s[1] = 0, 32767
    dnn_scores, dnn_actions = dnn_infer(layers, s)
    re_scores, re_actions = reacthd_infer(react, s)
    return "\n".join([
        "/* Golden baseline vectors, generated by navhd.export.golden. Do not edit. */",
        "#ifndef NAVHD_GOLDEN_BASELINE_VECTORS_H",
        "#define NAVHD_GOLDEN_BASELINE_VECTORS_H",
        "#include <stdint.h>",
        '#include "navhd/baselines.h"',
        f"#define GOLDEN_BASELINE_COUNT {len(s)}",
        dnn_c_source(layers, "golden_dnn"),
        reacthd_c_source(react, "golden_reacthd"),
        _arr("golden_baseline_input", "int16_t", s),
        _arr("golden_dnn_scores", "int32_t", dnn_scores),
        _arr("golden_dnn_action", "uint8_t", dnn_actions),
        _arr("golden_reacthd_scores", "int32_t", re_scores),
        _arr("golden_reacthd_action", "uint8_t", re_actions),
        "#endif",
        "",
    ])
