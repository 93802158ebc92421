"""Write the generated firmware sources that come from Python: the sine table and the golden
vectors. `python -m navhd.export.tables [--check]`; scripts/firmware.sh runs it before a build."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from navhd.export.fixed_point import c_sine_table_source

REPO = Path(__file__).resolve().parents[3]
SIN_TABLE_C = REPO / "firmware" / "src" / "sin_table.c"


def generated() -> dict[Path, str]:
    # torch-free numpy code only; adapt_golden builds on golden, so it is listed here, not there
    from navhd.export import adapt_golden, golden

    files = {SIN_TABLE_C: c_sine_table_source()}
    files.update(golden.generated_files())
    files[adapt_golden.ADAPT_VECTORS_H] = adapt_golden.adapt_vectors_header()
    return files


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="fail if a generated file is stale")
    args = parser.parse_args(argv)
    stale = []
    for path, text in generated().items():
        if path.exists() and path.read_text() == text:
            continue
        if args.check:
            stale.append(str(path.relative_to(REPO)))
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        print(f"tables: wrote {path.relative_to(REPO)}")
    if stale:
        print("tables: stale: " + ", ".join(stale))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
