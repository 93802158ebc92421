"""The early-exit trade-off (issue 16): each prefix-trained run's firmware cost against how it
drives, beside the shipped recipe's plain runs.

Reads only committed files: results/early-exit/bench_firmware_early_exit.json (the
statistical rule's mean instructions and agreement per run, from `bench/bench_firmware.py
--early-exit`) and results/early-exit/tests/<world>/<run>.csv (the run's test episodes).
Writes docs/early-exit-tradeoff.png; `--check` fails when that file is not what the committed
results draw (the plot is rendered without varying metadata, as the report's are).

    python bench/plot_early_exit.py [--check] [--results DIR --out PNG]
"""
from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "results" / "early-exit"
OUT = REPO / "docs" / "early-exit-tradeoff.png"
WORLDS = ("nominal", "field")
# issue 16's targets: half of the full path it measured (5,262), and the agreement floor
INSTRUCTIONS_TARGET = 2630
AGREEMENT_TARGET = 0.995
BAND = 0.95  # the shipping rule's recipe gate (docs/EARLY_TERMINATION.md)
# a prefix-trained run: its variant (adv44), after the recipe robust-rv when it re-validated
RUN_ID = re.compile(r"navhd-robust-((?:rv-)?adv\d+)-s(\d+)$")


def seed_distance(results: Path, world: str, run: str) -> float:
    """A run's test distance: the mean over its episodes in that world (the report's own
    schema-checked reader, so a CSV off the episodes schema is refused the same way)."""
    from navhd_bringup.experiments import schema
    from navhd_bringup.experiments.tables import read_rows

    path = results / "tests" / world / f"{run}.csv"
    values = [r["distance"] for r in read_rows(path, schema.EPISODES_COLUMNS)]
    if not values:
        raise ValueError(f"{path}: no test episodes")
    return statistics.fmean(values)


def load(results: Path = RESULTS
         ) -> tuple[dict[str, list[tuple[float, bool, dict[str, float]]]], dict[str, float]]:
    """Per variant: (instructions, meets agreement, {world: distance}) per run; and the
    control's mean distance per world over its seeds."""
    bench = json.loads((results / "bench_firmware_early_exit.json").read_text())["models"]
    variants: dict[str, list[tuple[float, bool, dict[str, float]]]] = {}
    for path, m in bench.items():
        match = RUN_ID.fullmatch(Path(path).parent.name)
        if match is None:
            raise ValueError(f"bench entry {path!r} is not a prefix-trained run of early-exit")
        stat = m["stat"]
        run = Path(path).parent.name
        variants.setdefault(match[1], []).append((
            float(stat["instructions_mean"]),
            float(stat["agreement_with_full_fixed"]) >= AGREEMENT_TARGET,
            {w: seed_distance(results, w, run) for w in WORLDS}))
    control = {}
    for w in WORLDS:
        runs = sorted(p.stem for p in (results / "tests" / w).glob("navhd-robust-s*.csv"))
        if not runs:
            raise ValueError(f"{results}: no control runs tested in {w}")
        control[w] = statistics.fmean(seed_distance(results, w, r) for r in runs)
    return variants, control


def render(variants, control) -> bytes:
    import matplotlib.style
    from matplotlib.figure import Figure
    from navhd_bringup.experiments.plots import png_bytes

    with matplotlib.style.context("default"):
        fig = Figure(figsize=(9.6, 4.0), dpi=100, layout="constrained")
        axes = fig.subplots(1, len(WORLDS))
        for ax, world in zip(axes, WORLDS, strict=True):
            for k, (name, runs) in enumerate(sorted(variants.items())):
                colour = f"C{k}"
                met = [(x, d[world]) for x, ok, d in runs if ok]
                missed = [(x, d[world]) for x, ok, d in runs if not ok]
                ax.scatter([x for x, _ in met], [y for _, y in met], color=colour, s=18,
                           label=f"{name} ({len(runs)} seeds)")
                ax.scatter([x for x, _ in missed], [y for _, y in missed], facecolors="none",
                           edgecolors=colour, s=18)
                ax.scatter([statistics.fmean(x for x, _, _ in runs)],
                           [statistics.fmean(d[world] for _, _, d in runs)], color=colour,
                           marker="D", s=70, edgecolors="black", zorder=3)
            ax.axhline(control[world], color="black", linewidth=1,
                       label="shipped recipe, mean over its seeds")
            ax.axhline(BAND * control[world], color="black", linewidth=1, linestyle="--",
                       label=f"{BAND:g} x that (the recipe gate)")
            ax.axvline(INSTRUCTIONS_TARGET, color="grey", linewidth=1, linestyle=":",
                       label=f"{INSTRUCTIONS_TARGET:,} instructions (target)")
            ax.set_title(f"{world}: test distance per run (50 episodes)", fontsize=10)
            ax.set_xlabel("statistical rule, mean instructions per inference")
            ax.set_ylabel("distance before a collision (m)")
            ax.grid(True, alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.suptitle("Early exit: hollow = agreement below 99.5%; diamond = the variant's mean",
                     fontsize=9)
        return png_bytes(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="fail if the committed plot is not what the results draw")
    parser.add_argument("--results", type=Path, default=RESULTS)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    png = render(*load(args.results))
    if args.check:
        if not args.out.is_file() or args.out.read_bytes() != png:
            print(f"{args.out} is stale: run python bench/plot_early_exit.py", file=sys.stderr)
            return 1
        return 0
    args.out.write_bytes(png)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
