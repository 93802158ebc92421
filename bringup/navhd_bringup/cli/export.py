"""`navhd export --model DIR/model.pt --out DIR`: quantize a NavHD checkpoint for the firmware.

Writes navhd_model_blob.h (link into the firmware: firmware/models/), navhd_model.bin (send over
the serial link in ModelChunk frames), export_report.json and, signed with the workspace's key
(or --sign-key), navhd_model.bin.sig: the detached Ed25519 signature (navhd.security.signing,
format FIXED_POINT, the blob's model version) that a bridge with `trusted_keys` requires.
--early-exit exact|stat [--checkpoints 32,48] writes a format 3 blob with early-exit
checkpoints (navhd.export.early_exit). Prints the report. Exits 1 when the fixed-point model
agrees with the float one on fewer than 99% of held-out observations, 2 on an unusable
checkpoint or signing key.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

FORMAT_FIXED_POINT = 2  # navhd_msgs/ModelUpdate.FORMAT_FIXED_POINT
SIGNING_KEY_NAME = "navhd_signing.key"


def default_signing_key() -> Path:
    """The workspace's key (`navhd keys generate`, or the first `navhd bringup`)."""
    from navhd_bringup.security import keys_dir

    return keys_dir() / SIGNING_KEY_NAME


def _checkpoints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a list of dimensions: {text!r}") from exc


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", type=Path, required=True, help="checkpoint, e.g. RUN/model.pt")
    parser.add_argument("--out", type=Path, required=True, help="folder for header and blob")
    parser.add_argument("--version", type=int, default=None,
                        help="model_version to stamp (default: the checkpoint's, else 1)")
    parser.add_argument("--observations", type=int, default=4000,
                        help="held-out simulator frames for the agreement check")
    parser.add_argument("--seed", type=int, default=0, help="seed of the held-out rollouts")
    parser.add_argument("--early-exit", choices=("none", "exact", "stat"), default="none",
                        help="blob format 3 with early-exit checkpoints: the exact rule (always "
                             "the full sum's action) or the statistical one (thresholds fitted "
                             "on the calibration frames only, >= 99.8%% agreement there); "
                             "default "
                             "none (format 2, the full path)")
    parser.add_argument("--checkpoints", type=_checkpoints, default=None, metavar="M,M",
                        help="early-exit checkpoints in dimensions (multiples of 4), default: "
                             "the cheapest set on the calibration frames within +3%% worst case")
    sign = parser.add_mutually_exclusive_group()
    sign.add_argument("--sign-key", type=Path, default=None,
                      help="Ed25519 private key that signs the blob (writes "
                           "navhd_model.bin.sig); default: .navhd/keys/navhd_signing.key "
                           "(under $NAVHD_KEYS_DIR when set) when that file exists, else the "
                           "blob is left unsigned")
    sign.add_argument("--no-sign", action="store_true", help="write no signature")


def run(args: argparse.Namespace) -> int:
    import torch
    from navhd_sim.rollouts import simulated_ranges

    from navhd.checkpoint import CheckpointError
    from navhd.export.exporter import AGREEMENT_TARGET, export_checkpoint
    from navhd.security.signing import Signer

    signer = None
    key = None if args.no_sign else args.sign_key or default_signing_key()
    if key is not None and (args.sign_key is not None or key.is_file()):
        try:
            signer = Signer.from_file(key)  # before the export: a bad key costs nothing
        except ValueError as exc:
            print(f"navhd export: --sign-key: {exc}", file=sys.stderr)
            return 2
    torch.set_num_threads(1)
    try:
        report = export_checkpoint(args.model, args.out, version=args.version,
                                   frames=simulated_ranges,
                                   observations=args.observations, seed=args.seed,
                                   early_exit=args.early_exit, checkpoints=args.checkpoints)
    except (CheckpointError, ValueError, OSError) as exc:
        print(f"navhd export: {exc}", file=sys.stderr)
        return 2
    doc = asdict(report)
    doc["signature"] = None
    if signer is not None:
        from navhd.security.signing import write_signature

        sig = write_signature(report.blob, signer, report.model_version, FORMAT_FIXED_POINT)
        doc["signature"] = {"file": str(sig), "key_id": signer.key_id}
    else:
        why = "--no-sign" if args.no_sign else f"no {key}"
        print(f"navhd export: the blob is not signed ({why}): a bridge with trusted_keys will "
              f"refuse it", file=sys.stderr)
    print(json.dumps(doc, indent=2))
    if not report.meets_target:
        print(f"navhd export: agreement {report.agreement:.4f} is below the "
              f"{AGREEMENT_TARGET:.2f} target", file=sys.stderr)
        return 1
    return 0
