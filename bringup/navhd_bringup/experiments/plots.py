"""The report's PNG plots, rendered to bytes that do not change between runs.

No pyplot and no global backend: each figure is a bare `Figure` on an Agg canvas, drawn under
matplotlib's default style (a user's matplotlibrc cannot change the bytes), at a fixed size and
DPI, saved without the "Software" text chunk (the only varying metadata matplotlib writes in a
PNG).
"""
from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass

import matplotlib
import matplotlib.style
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

SIZE_IN = (6.4, 3.8)
DPI = 100


@dataclass(frozen=True)
class Series:
    """One line: its label, x values, mean and confidence band (NaN where the band is
    undefined, e.g. a single seed)."""

    label: str
    x: Sequence[float]
    mean: Sequence[float]
    lo: Sequence[float]
    hi: Sequence[float]


@dataclass(frozen=True)
class Bar:
    """One bar of a grouped bar chart: which cluster (x tick), which series (colour)."""

    cluster: str
    series: str
    mean: float
    lo: float
    hi: float


def png_bytes(fig: Figure) -> bytes:
    """A figure as PNG bytes that do not change between runs (no "Software" chunk)."""
    buf = io.BytesIO()
    FigureCanvasAgg(fig).print_png(buf, metadata={"Software": None})
    return buf.getvalue()


def _new_figure() -> Figure:
    fig = Figure(figsize=SIZE_IN, dpi=DPI, layout="constrained")
    return fig


def curves_png(series: Sequence[Series], *, title: str, xlabel: str, ylabel: str,
               log2_x: bool = False, markers: bool = False,
               points: Sequence[tuple[float, float, str]] = ()) -> bytes:
    """Lines of the mean with a shaded 95% band, one per series; `points` (x, y, label) are
    single values drawn as black stars (the paper's numbers)."""
    with matplotlib.style.context("default"):
        fig = _new_figure()
        ax = fig.add_subplot()
        for s in series:
            line = ax.plot(s.x, s.mean, label=s.label, marker="o" if markers else None,
                           markersize=4)[0]
            band = [(x, lo, hi) for x, lo, hi in zip(s.x, s.lo, s.hi, strict=True)
                    if not (math.isnan(lo) or math.isnan(hi))]
            if band:
                xs, los, his = zip(*band, strict=True)
                ax.fill_between(xs, los, his, color=line.get_color(), alpha=0.2, linewidth=0)
        for x, y, label in points:
            ax.plot([x], [y], linestyle="none", marker="*", markersize=10, color="black",
                    label=label)
        if log2_x:
            ax.set_xscale("log", base=2)
            ticks = sorted({x for s in series for x in s.x})
            ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
            ax.minorticks_off()
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        if series or points:
            ax.legend(fontsize=8)
        return png_bytes(fig)


def bars_png(bars: Sequence[Bar], *, title: str, ylabel: str) -> bytes:
    """Grouped bars (clusters along x, one colour per series) with 95% CI whiskers."""
    clusters = list(dict.fromkeys(b.cluster for b in bars))
    names = list(dict.fromkeys(b.series for b in bars))
    width = 0.8 / max(len(names), 1)
    with matplotlib.style.context("default"):
        fig = _new_figure()
        ax = fig.add_subplot()
        for j, name in enumerate(names):
            mine = [b for b in bars if b.series == name]
            xs = [clusters.index(b.cluster) + (j - (len(names) - 1) / 2) * width for b in mine]
            means = [b.mean for b in mine]
            # matplotlib wants whisker lengths below and above; none where the CI is undefined.
            err = [[0.0 if math.isnan(b.lo) else b.mean - b.lo for b in mine],
                   [0.0 if math.isnan(b.hi) else b.hi - b.mean for b in mine]]
            ax.bar(xs, means, width=width, label=name, yerr=err, capsize=3)
        ax.set_xticks(range(len(clusters)), clusters)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(ylabel)
        ax.grid(True, axis="y", alpha=0.3)
        if names:
            ax.legend(fontsize=8)
        return png_bytes(fig)
