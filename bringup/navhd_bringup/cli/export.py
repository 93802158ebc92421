"""`navhd export --model DIR/model.pt --out DIR`: quantize a NavHD checkpoint for the firmware.

Writes navhd_model_blob.h (link into the firmware: firmware/models/), navhd_model.bin (send over
the serial link in ModelChunk frames) and export_report.json, and prints the report. Exits 1 when
the fixed-point model agrees with the float one on fewer than 99% of held-out observations.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", type=Path, required=True, help="checkpoint, e.g. RUN/model.pt")
    parser.add_argument("--out", type=Path, required=True, help="folder for header and blob")
    parser.add_argument("--version", type=int, default=None,
                        help="model_version to stamp (default: the checkpoint's, else 1)")
    parser.add_argument("--observations", type=int, default=4000,
                        help="held-out simulator frames for the agreement check")
    parser.add_argument("--seed", type=int, default=0, help="seed of the held-out rollouts")


def run(args: argparse.Namespace) -> int:
    import torch
    from navhd_sim.rollouts import simulated_ranges

    from navhd.checkpoint import CheckpointError
    from navhd.export.exporter import AGREEMENT_TARGET, export_checkpoint

    torch.set_num_threads(1)
    try:
        report = export_checkpoint(args.model, args.out, version=args.version,
                                   frames=simulated_ranges,
                                   observations=args.observations, seed=args.seed)
    except (CheckpointError, ValueError, OSError) as exc:
        print(f"navhd export: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(asdict(report), indent=2))
    if not report.meets_target:
        print(f"navhd export: agreement {report.agreement:.4f} is below the "
              f"{AGREEMENT_TARGET:.2f} target", file=sys.stderr)
        return 1
    return 0
