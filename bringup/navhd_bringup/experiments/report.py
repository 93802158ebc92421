"""`navhd report`: docs/RESULTS.md and its plots, from the CSVs under results/ alone.

Each experiment (results/<exp>/, the files of `schema`) becomes one section: a plot per kind of
data it holds (learning curves, test episodes, imitation accuracy), a table of every headline
number with n, mean, 95% bootstrap CI and Welch / Mann-Whitney p-values against NavHD, the paper's
figure beside ours where the paper gives one, the command that produced it and the wall time from
runs.csv. Hand-written discussion lives in docs/results/notes/<exp>.md and is included under its
section, so regenerating never loses it. `build_report` returns every file's bytes; nothing in
them depends on the clock, the machine or the working directory, so the same CSVs give the same
bytes (what `navhd report --check` relies on).
"""
from __future__ import annotations

import shlex
from collections import defaultdict
from pathlib import Path

import yaml

from navhd_bringup.experiments import schema
from navhd_bringup.experiments.sections import (
    Sink,
    curves_section,
    duration,
    episodes_section,
    finite,
    firmware_section,
    imitation_section,
)
from navhd_bringup.experiments.tables import Row, read_experiment

SPECS_DIR = Path(__file__).resolve().parents[2] / "config" / "experiments"
"""bringup/config/experiments/<exp>.yaml: the specs, read for their titles only."""

EXPERIMENTS = ["fig4a", "fig4b", "fig4c", "fig4d", "fig5a", "fig5b", "table4"]
"""The paper's experiments, in the paper's order; others found under results/ follow, sorted."""

# exp -> (paper figure, title), used where the spec has none
DEFAULT_INFO = {
    "fig4a": ("Fig. 4a", "DQN learning curves, NavHD against DNN and ReactHD"),
    "fig4b": ("Fig. 4b", "zero-shot transfer: distance before a collision"),
    "fig4c": ("Fig. 4c", "larger (qual) baselines and LDC in NavHD's Q-learning"),
    "fig4d": ("Fig. 4d", "encoder ablations: no trigonometric activation, permutation history"),
    "fig5a": ("Fig. 5a", "imitation test accuracy against the sensor count"),
    "fig5b": ("Fig. 5b", "DQN with 8 against 108 sensors"),
    "table4": ("Table IV", "resource usage on the target hardware"),
}

FINISHED = {"done"}
"""runs.csv statuses of a finished run stage (the runner writes done, failed, partial, pending,
skipped); any other makes the section "partial"."""


def _runs_lines(results: Path, rows: list[Row]) -> list[str]:
    total = sum(finite(r["wall_s"] for r in rows))
    status: dict[str, int] = defaultdict(int)
    for r in rows:
        status[r["status"]] += 1
    by_stage: dict[str, float] = defaultdict(float)
    for r in rows:
        by_stage[r["stage"]] += sum(finite([r["wall_s"]]))
    stages = ", ".join(f"{s} {duration(t)}" for s, t in sorted(by_stage.items()))
    counts = ", ".join(f"{n} {s}" for s, n in sorted(status.items()))
    noun = "run stage" if len(rows) == 1 else "run stages"
    out = [f"Wall time: {duration(total)} summed over its {len(rows)} {noun} ({stages}); "
           f"parallel runs overlap, so the elapsed time was shorter. Run stages: {counts}."]
    example = _example_commands(results, rows)
    if example:
        out.append("")
        out.append("One run of each stage, as runs.csv records it:")
        out.append("")
        out += [f"- {stage}: `{cmd}`" for stage, cmd in example]
    return out + [""]


def _example_commands(results: Path, rows: list[Row]) -> list[tuple[str, str]]:
    """The first run's command of each stage, the results folder given by its name and the
    interpreter as plain `python`; a command still holding an absolute path is left out, since
    it would make the report machine-specific."""
    out = []
    absolute = f"{results.resolve()}/"
    for stage in sorted({r["stage"] for r in rows}):
        first = sorted((r for r in rows if r["stage"] == stage), key=lambda r: r["run"])[0]
        parts = []
        for part in first["command"].replace(absolute, f"{results.name}/").split(" && "):
            try:
                words = shlex.split(part)
            except ValueError:
                words = []
            if words and words[0].startswith("/") and Path(words[0]).name.startswith("python"):
                words[0] = "python"
            parts.append(words)
        if all(parts) and not any(w.startswith("/") for words in parts for w in words):
            out.append((stage, " && ".join(shlex.join(words) for words in parts)))
    return out


def _spec_info(specs: Path, exp: str) -> tuple[str, str]:
    figure, title = DEFAULT_INFO.get(exp, ("", exp))
    path = specs / f"{exp}.yaml"
    if path.is_file():
        doc = yaml.safe_load(path.read_text())
        if isinstance(doc, dict):
            title = doc["title"] if isinstance(doc.get("title"), str) else title
            for key in ("figure", "paper"):
                if isinstance(doc.get(key), str):
                    figure = doc[key]
                    break
    return figure, title


def _section(rep: Sink, exp: str, notes_dir: Path) -> tuple[list[str], str]:
    """The section's lines and its one-word state for the contents list."""
    figure, title = _spec_info(rep.specs, exp)
    out = [f"## {exp}: {title}", ""]
    if figure:
        out += [f"Paper: {figure}. Produced by `navhd experiment {exp}`.", ""]
    else:
        out += [f"Produced by `navhd experiment {exp}`.", ""]
    data = read_experiment(rep.results / exp) if (rep.results / exp).is_dir() else {}
    filled = {name: rows for name, rows in data.items() if rows and name != schema.RUNS}
    if not filled:
        out += [f"not run yet: `navhd experiment {exp}`", ""]
        state = "not run yet"
    else:
        runs = data.get(schema.RUNS, [])
        if not runs:
            state = "reported, no runs.csv"
            out += ["No runs.csv: whether the grid is complete, and its wall time, are unknown.",
                    ""]
        elif all(r["status"] in FINISHED for r in runs):
            state = "complete"
        else:
            state = "partial"
            out += ["Partial: not every run of the grid has finished (see the run stages' "
                    "status below); what is here is reported as it is.", ""]
        if schema.CURVES in filled:
            out += curves_section(rep, exp, filled[schema.CURVES])
        if schema.EPISODES in filled:
            out += episodes_section(rep, exp, filled[schema.EPISODES])
        if schema.IMITATION in filled:
            out += imitation_section(rep, exp, filled[schema.IMITATION])
        if schema.FIRMWARE in filled:
            out += firmware_section(filled[schema.FIRMWARE])
        if runs:
            out += _runs_lines(rep.results, runs)
    notes = notes_dir / f"{exp}.md"
    if notes.is_file():
        out += ["### Discussion", "", notes.read_text().strip(), ""]
    return out, state


HEADER = f"""# Results

Every figure and table below is regenerated by `navhd report` from the CSVs under `results/`
alone (`navhd report --check` fails when this file is stale); the experiments themselves are run
by `navhd experiment NAME` (specs in `bringup/config/experiments/`). Do not edit this file by
hand: discussion goes in `docs/results/notes/<experiment>.md`, which is included under its
section.

Rules fixed before any test episode was seen: the final policy of a training run is its last
checkpoint; in-training evaluations use validation seeds (training seed + 10,000); test episodes
use seeds `TEST_SEED_BASE + training seed` = {schema.TEST_SEED_BASE} + s, disjoint from both, and
the same for every model (paired episodes). Every number is given with its n, its mean and a 95%
percentile-bootstrap confidence interval (10,000 resamples, seeded); each model is tested against
NavHD with Welch's t-test and the Mann-Whitney U test (two-sided). For training comparisons the
unit is the training seed; test episodes are listed with their own n beside it.
"""


def experiments_in(results: Path) -> list[str]:
    """The paper's experiments, then any other directory of results/ holding a schema CSV."""
    extra = []
    if results.is_dir():
        for d in sorted(p for p in results.iterdir() if p.is_dir()):
            if d.name not in EXPERIMENTS and any((d / n).is_file() for n in
                                                  (schema.CURVES, schema.EPISODES,
                                                   schema.IMITATION, schema.FIRMWARE)):
                extra.append(d.name)
    return EXPERIMENTS + extra


def build_report(results: Path, out: Path, specs: Path = SPECS_DIR) -> dict[Path, bytes]:
    """Every file of the report: `out` (the Markdown) and its PNGs under out's folder/results/.

    Args:
        results: the folder of results/<exp>/*.csv.
        out: where the Markdown goes (docs/RESULTS.md); plots go next to it in results/, and
            hand-written notes are read from results/notes/<exp>.md there.
        specs: the folder of the experiment specs (their titles).

    Raises ValueError on a CSV that does not follow the schema.
    """
    plots = plot_dir(out)
    rep = Sink(results=results, specs=specs, plot_dir=plots, files={})
    body: list[str] = []
    contents: list[str] = []
    for exp in experiments_in(results):
        lines, state = _section(rep, exp, plots / "notes")
        body += lines
        contents.append(f"- [{exp}](#{exp}-{_anchor(_spec_info(specs, exp)[1])}): {state}")
    intro = plots / "notes" / "intro.md"
    head = [HEADER]
    if intro.is_file():
        head += [intro.read_text().strip(), ""]
    text = "\n".join(head + contents + [""] + body).rstrip("\n") + "\n"
    rep.files[out] = text.encode()
    return rep.files


def _anchor(title: str) -> str:
    """GitHub's heading anchor of "<exp>: <title>" minus the "<exp>-" it starts with."""
    keep = "".join(c for c in title.lower() if c.isalnum() or c in " -_")
    return keep.replace(" ", "-")


def plot_dir(out: Path) -> Path:
    """Where the report at `out` keeps its plots (and, in notes/, its hand-written parts)."""
    return out.parent / "results"


def orphan_plots(files: dict[Path, bytes], out: Path) -> list[Path]:
    """PNGs in the plot folder that this report no longer makes (an experiment's data gone)."""
    folder = plot_dir(out)
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.glob("*.png") if p not in files)


def write_report(files: dict[Path, bytes], out: Path) -> None:
    """Write every file and remove the plot folder's PNGs the report no longer makes."""
    for path, data in sorted(files.items()):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    for path in orphan_plots(files, out):
        path.unlink()


def stale_files(files: dict[Path, bytes], out: Path) -> list[Path]:
    """The report's files that are missing on disk or differ from what would be written, and
    PNGs that writing would remove."""
    differ = [p for p, data in sorted(files.items())
              if not p.is_file() or p.read_bytes() != data]
    return differ + orphan_plots(files, out)
