"""`navhd report`: write docs/RESULTS.md and its plots (docs/results/*.png) from results/.

Reads only the experiment CSVs (navhd_bringup.experiments.schema) and the specs' titles, so the
same committed CSVs regenerate the same bytes. `--check` writes nothing and exits 1 when the
committed report differs from what would be written (the test suite's staleness check); a CSV
that breaks the schema exits 2 with the file and line.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--results", type=Path, default=Path("results"),
                        help="folder of results/<experiment>/*.csv (default: results/)")
    parser.add_argument("--out", type=Path, default=Path("docs/RESULTS.md"),
                        help="the Markdown to write; plots go to results/ beside it "
                             "(default: docs/RESULTS.md)")
    parser.add_argument("--specs", type=Path, default=None,
                        help="folder of the experiment specs, for titles "
                             "(default: bringup/config/experiments/)")
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit 1 if regenerating would change a file")


def run(args: argparse.Namespace) -> int:
    from navhd_bringup.experiments.report import (
        SPECS_DIR,
        build_report,
        stale_files,
        write_report,
    )

    try:
        files = build_report(args.results, args.out, args.specs or SPECS_DIR)
    except (ValueError, OSError) as exc:
        print(f"navhd report: {exc}", file=sys.stderr)
        return 2
    if args.check:
        stale = stale_files(files, args.out)
        for path in stale:
            print(f"navhd report: stale: {path}", file=sys.stderr)
        if stale:
            print("navhd report: run `navhd report` and commit the result", file=sys.stderr)
        return 1 if stale else 0
    write_report(files, args.out)
    print(f"navhd report: wrote {args.out} and {len(files) - 1} plot(s)")
    return 0
