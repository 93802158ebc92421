"""The report's sections over one experiment's rows: learning curves, test episodes, imitation
accuracy and the firmware table, each a plot (through `Sink`) and Markdown tables of n, mean,
95% bootstrap CI and Welch / Mann-Whitney p-values against NavHD, the paper beside ours.

Formatting is fixed (digits per quantity, "–" for undefined, "<0.001" below a thousandth) so the
same rows always give the same text.
"""
from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from navhd_bringup.experiments import schema
from navhd_bringup.experiments.plots import Bar, Series, bars_png, curves_png
from navhd_bringup.experiments.stats import (
    Summary,
    mann_whitney_p,
    ratio_ci,
    summarize,
    welch_p,
)
from navhd_bringup.experiments.tables import Row, read_experiment

MODEL_ORDER = ["navhd", "dnn", "reacthd", "dnn-qual", "reacthd-qual", "ldc", "ldc-bin",
               "navhd-notrig", "navhd-perm", "onlinehd"]
REFERENCE_MODEL = "navhd"
REFERENCE_SENSORS = 8
PAPER_RECIPE = "paper"
ORACLE_POLICY = "oracle"


def recipe_of(row: Row) -> str:
    """A row's training recipe, from its run id (spec.run_id: "navhd-s0", "navhd-d108-s0",
    "navhd-robust-s0", "navhd-robust-d108-s0", "navhd-robust-mix-s0"), with its stage's variant
    when it has one ("navhd-robust-adv44-s0": "robust-adv44"); the CSVs name it nowhere else."""
    parts = [p for p in str(row["run"])[len(str(row["model"])):].split("-") if p][:-1]
    named = [p for p in parts if not (p[:1] == "d" and p[1:].isdigit())]
    return "-".join(named) if named else PAPER_RECIPE
BORROW_FROM = "fig4a"
"""Where a figure without NavHD runs of its own (4c, 4d) takes its NavHD curves from."""


@dataclass(frozen=True)
class Group:
    """What one line, bar or table row is about."""

    model: str
    sensors: int
    policy: str = "float"
    source: str = ""
    """The experiment its runs come from when not the one reported (borrowed reference)."""
    recipe: str = PAPER_RECIPE
    """The training recipe (`navhd train --recipe`) of its runs."""

    def sort_key(self) -> tuple[int, str, int, int, str, str, bool, str]:
        rank = MODEL_ORDER.index(self.model) if self.model in MODEL_ORDER else len(MODEL_ORDER)
        return (rank, self.model, self.sensors, self.policy != "float", self.policy, self.source,
                self.recipe != PAPER_RECIPE, self.recipe)

    def label(self, with_sensors: bool, with_recipe: bool = False) -> str:
        if self.policy == ORACLE_POLICY:  # plays the world itself, whatever model it is filed by
            return "oracle (full state, searches with the simulator)"
        text = self.model
        if with_sensors:
            text += f" ({self.sensors} sensors)"
        if with_recipe and self.policy in ("float", "firmware"):
            text += f", {self.recipe} recipe"
        if self.policy == "firmware":
            text += ", firmware in the loop"
        elif self.policy != "float":
            text += f", {self.policy}"
        if self.source:
            text += f" (from {self.source})"
        return text


# The paper's numbers or claims beside ours: exp -> table -> (model, sensors or None) -> text.
# Section V gives few numbers; where it gives only a figure or a claim, that is what is quoted.
PAPER: dict[str, dict[str, dict[tuple[str, int | None], str]]] = {
    "fig4a": {"reward": {
        ("navhd", None): "about 2x DNN and ReactHD (figure only; no number in the text)",
        ("dnn", None): "about half of NavHD (figure only)",
        ("reacthd", None): "about half of NavHD (figure only)",
    }},
    "fig4b": {"field distance": {
        ("navhd", None): "real robot: several of 10 trials past 6 m",
        ("dnn", None): "real robot: mostly under 3 m, often 0.5-1.5 m",
        ("reacthd", None): "real robot: mostly under 3 m",
    }},
    "fig4c": {"reward": {
        ("navhd", None): "above every baseline (figure only)",
        ("dnn-qual", None): "slightly above dnn, under 400",
        ("reacthd-qual", None): "slightly above reacthd, under 400",
        ("ldc", None): "below NavHD (figure only)",
        # the paper does not say which LDC it ran; its figure has one LDC line
        ("ldc-bin", None): "below NavHD (figure only)",
    }},
    "fig4d": {"reward": {
        ("navhd-notrig", None): "converges below the baselines (figure only)",
        ("navhd-perm", None): "converges below the baselines (figure only)",
    }},
    "fig5a": {"test accuracy": {
        ("navhd", 8): "63.39% (ours-opt)",
        ("navhd", 108): "its highest, above both baselines (ours-qual; figure only)",
        ("dnn", None): "stable across sensor counts (figure only)",
    }},
    "fig5b": {"reward": {
        ("navhd", 8): "higher than 108 sensors, larger variance (ours-opt)",
        ("navhd", 108): "improves steadily, converges lower (ours-qual)",
    }},
}

# The paper's numbers drawn into our plots: exp -> (x, y, label).
PAPER_POINTS: dict[str, list[tuple[float, float, str]]] = {
    "fig5a": [(8, 63.39, "paper: NavHD, 8 sensors")],
}


def _paper(exp: str, table: str, group: Group) -> str:
    notes = PAPER.get(exp, {}).get(table, {})
    return notes.get((group.model, group.sensors), notes.get((group.model, None), ""))


# ---------------------------------------------------------------- formatting (fixed, locale-free)

def _f(x: float, digits: int) -> str:
    return "–" if math.isnan(x) else f"{x:.{digits}f}"


def _ci(s: Summary, digits: int) -> str:
    return "–" if math.isnan(s.lo) else f"[{s.lo:.{digits}f}, {s.hi:.{digits}f}]"


def _p(x: float) -> str:
    if math.isnan(x):
        return "–"
    return "<0.001" if x < 0.001 else f"{x:.3f}"


def _span(values: Iterable[float]) -> str:
    vals = sorted({int(v) for v in values if not math.isnan(v)})
    if not vals:
        return "–"
    return str(vals[0]) if vals[0] == vals[-1] else f"{vals[0]}-{vals[-1]}"


def duration(seconds: float) -> str:
    s = int(round(seconds))
    h, rest = divmod(s, 3600)
    m, sec = divmod(rest, 60)
    if h:
        return f"{h} h {m:02d} min"
    return f"{m} min {sec:02d} s" if m else f"{sec} s"


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(cell.replace("|", "\\|") for cell in r) + " |" for r in rows]
    return lines + [""]


def finite(values: Iterable[float]) -> list[float]:
    return [v for v in values if not math.isnan(v)]


# ---------------------------------------------------------------- the comparison table

def _comparison_rows(samples: dict[Group, list[float]], refs: dict[Group, Group | None],
                     labels: dict[Group, str], digits: int, paper: dict[Group, str],
                     extra: dict[Group, list[str]] | None = None) -> list[list[str]]:
    """One row per group: label, n, mean, CI, Welch p and Mann-Whitney p against its reference
    (the reference's own row says so), any extra cells, the paper's note."""
    rows = []
    for g in sorted(samples, key=Group.sort_key):
        s = summarize(samples[g])
        ref = refs.get(g)
        if ref == g:
            pw = pm = "(reference)"
        elif ref is None or ref not in samples:
            pw = pm = "–"
        else:
            pw = _p(welch_p(samples[g], samples[ref]))
            pm = _p(mann_whitney_p(samples[g], samples[ref]))
        rows.append([labels[g], str(s.n), _f(s.mean, digits), _ci(s, digits), pw, pm,
                     *(extra[g] if extra else []), paper.get(g, "")])
    return rows


def _reference(groups: Iterable[Group]) -> Group | None:
    navhd = sorted((g for g in groups if g.model == REFERENCE_MODEL and g.policy == "float"),
                   key=lambda g: (g.sensors != REFERENCE_SENSORS, g.recipe != PAPER_RECIPE,
                                  g.sensors, g.source, g.recipe))
    return navhd[0] if navhd else None


# ---------------------------------------------------------------- sections

@dataclass
class Sink:
    results: Path
    specs: Path
    plot_dir: Path
    """Where the PNGs go (docs/results/); Markdown links to them are relative to the .md."""
    files: dict[Path, bytes]

    def plot(self, name: str, png: bytes) -> str:
        self.files[self.plot_dir / name] = png
        return f"![{name}]({self.plot_dir.name}/{name})"


def _curve_runs(rows: list[Row], source: str = "") -> dict[Group, dict[str, list[Row]]]:
    runs: dict[Group, dict[str, list[Row]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        runs[Group(r["model"], int(r["sensors"]), source=source, recipe=recipe_of(r))][
            r["run"]].append(r)
    for by_run in runs.values():
        for run_rows in by_run.values():
            run_rows.sort(key=lambda r: r["episode"])
    return runs


def _at_episode(run_rows: list[Row], episode: float, key: str) -> float:
    """The value of the last evaluation at or before `episode`."""
    before = [r for r in run_rows if r["episode"] <= episode]
    return before[-1][key] if before else math.nan


def curves_section(rep: Sink, exp: str, rows: list[Row]) -> list[str]:
    runs = _curve_runs(rows)
    out: list[str] = []
    if _reference(runs) is None and exp != BORROW_FROM:
        borrowed = rep.results / BORROW_FROM / schema.CURVES
        profiles = {r["profile"] for r in rows}
        if borrowed.is_file():
            extra = [r for r in read_experiment(rep.results / BORROW_FROM)[schema.CURVES]
                     if r["model"] == REFERENCE_MODEL and r["profile"] in profiles]
            runs.update(_curve_runs(extra, source=BORROW_FROM))
            if extra:
                out.append(f"This experiment trains no NavHD of its own; NavHD's runs are "
                           f"{BORROW_FROM}'s (same profile), compared at the same episode.")
                out.append("")
    groups = sorted(runs, key=Group.sort_key)
    many = len({g.sensors for g in groups}) > 1
    recipes = len({g.recipe for g in groups}) > 1

    def label(g: Group) -> str:
        return g.label(many, recipes)

    series = []
    for g in groups:
        episodes = sorted({r["episode"] for rr in runs[g].values() for r in rr})
        points = [summarize(finite(_at_exact(rr, ep) for rr in runs[g].values()))
                  for ep in episodes]
        series.append(Series(label(g), episodes, [p.mean for p in points],
                             [p.lo for p in points], [p.hi for p in points]))
    profile = ", ".join(sorted({r["profile"] for r in rows}))
    out.append(rep.plot(f"{exp}-curves.png", curves_png(
        series, title=f"{exp}: evaluation reward ({profile}), mean and 95% CI over seeds",
        xlabel="training episode", ylabel="mean evaluation reward")))
    out.append("")

    reached = {(g, run): rr[-1]["episode"] for g in groups for run, rr in runs[g].items()}
    common = min(reached.values())
    out.append(f"Headline: each run's evaluation at episode {int(common)}, the last one every "
               f"run of this figure reached (runs reached {_span(reached.values())}); the unit "
               f"is the training seed (one value per run: the mean over that evaluation's "
               f"greedy trials, on validation seeds). Profile: {profile}.")
    out.append("")
    ref = _reference(groups)
    for key, name, digits, table in [("eval_reward_mean", "reward", 1, "reward"),
                                     ("eval_distance_mean", "distance (m)", 2, "distance")]:
        samples = {g: finite(_at_episode(rr, common, key) for rr in runs[g].values())
                   for g in groups}
        head = ["model", "n (seeds)", f"mean {name}", "95% CI", "Welch p vs NavHD",
                "Mann-Whitney p vs NavHD", "episodes reached", "paper"]
        out += _table(head, _comparison_rows(
            samples, {g: ref for g in groups}, {g: label(g) for g in groups}, digits,
            {g: _paper(exp, table, g) for g in groups},
            {g: [_span(reached[(g, run)] for run in runs[g])] for g in groups}))
    return out


def _at_exact(run_rows: list[Row], episode: float) -> float:
    for r in run_rows:
        if r["episode"] == episode:
            return float(r["eval_reward_mean"])
    return math.nan


def episodes_section(rep: Sink, exp: str, rows: list[Row]) -> list[str]:
    out: list[str] = []
    profiles = sorted({r["eval_profile"] for r in rows}, key=lambda p: (p != "nominal", p))
    groups = sorted({_episode_group(r) for r in rows}, key=Group.sort_key)
    many = len({g.sensors for g in groups}) > 1
    recipes = len({g.recipe for g in groups if g.policy != ORACLE_POLICY}) > 1
    trained = sorted({r["train_profile"] for r in rows})
    final = ("the last checkpoint of each run" if not recipes else
             "each run's policy as its recipe chooses it: the paper's last checkpoint, the robust "
             "recipe's best.pt (docs/ROBUST.md)")
    out.append(f"Test episodes of the final policies ({final}, trained in "
               f"{', '.join(trained)} for {_span(r['train_episodes'] for r in rows)} episodes), "
               f"on test seeds {schema.TEST_SEED_BASE} + training seed, disjoint from training "
               f"and validation. The unit for the tests is the training seed (its mean over its "
               f"episodes); the episodes' own n and CI are listed beside it. An episode ends at a "
               f"collision or the time limit, so a distance without a collision is a lower bound.")
    out.append("")

    # seed means per (profile, group): the unit of the comparisons
    by_seed: dict[tuple[str, Group], dict[float, list[Row]]] = defaultdict(
        lambda: defaultdict(list))
    for r in rows:
        by_seed[(r["eval_profile"], _episode_group(r))][r["seed"]].append(r)

    bars = []
    for prof in profiles:
        for g in groups:
            if (prof, g) in by_seed:
                s = summarize([_mean(e["distance"] for e in eps)
                               for eps in by_seed[(prof, g)].values()])
                bars.append(Bar(Group(g.model, g.sensors, recipe=g.recipe).label(many, recipes),
                                f"{prof}, {g.policy}",
                                s.mean, s.lo, s.hi))
    out.append(rep.plot(f"{exp}-episodes.png", bars_png(
        bars, title=f"{exp}: distance before a collision, mean and 95% CI over seeds",
        ylabel="distance (m)")))
    out.append("")

    for prof in profiles:
        mine = [g for g in groups if (prof, g) in by_seed]
        ref = _reference(mine)
        for key, name, digits in [("distance", "distance (m)", 2), ("reward", "reward", 1)]:
            samples = {g: [_mean(e[key] for e in eps) for eps in by_seed[(prof, g)].values()]
                       for g in mine}

            # the oracle's mean in this world, when it played it: the ceiling beside each row
            oracle = [_mean(v) for g, v in samples.items() if g.policy == ORACLE_POLICY]
            ceiling = oracle[0] if key == "distance" and len(oracle) == 1 else None
            extra = {}
            for g in mine:
                eps = [e for es in by_seed[(prof, g)].values() for e in es]
                s = summarize([e[key] for e in eps])
                hits = sum(e["collision"] for e in eps)
                extra[g] = [str(s.n), _ci(s, digits), f"{hits}/{s.n}"]
                if key == "distance":  # a ratio of rewards, which cross zero, says nothing
                    extra[g].append(_ratio(samples, g, ref))
                if ceiling is not None:
                    extra[g].append(f"{_mean(samples[g]) / ceiling:.2f}" if ceiling > 0
                                    else "–")
            out.append(f"**{prof}, {name}**")
            out.append("")
            head = ["model", "n (seeds)", f"mean {name}", "95% CI (seeds)", "Welch p vs NavHD",
                    "Mann-Whitney p vs NavHD", "n (episodes)", "95% CI (episodes)",
                    "collisions",
                    *(["ratio to the reference [95% CI]"] if key == "distance" else []),
                    *(["of the oracle's"] if ceiling is not None else []),
                    "paper"]
            table = f"{prof} {key}"
            out += _table(head, _comparison_rows(
                samples, {g: ref for g in mine}, {g: g.label(many, recipes) for g in mine},
                digits, {g: _paper(exp, table, g) for g in mine}, extra))
    return out


def _ratio(samples: dict[Group, list[float]], g: Group, ref: Group | None) -> str:
    """mean(g) / mean(ref) over seeds with its bootstrap interval: what "within 5% of" asks."""
    if ref is None or ref not in samples:
        return "–"
    if g == ref:
        return "1 (reference)"
    r, lo, hi = ratio_ci(samples[g], samples[ref])
    if math.isnan(r):
        return "–"
    # three decimals on the point: a gate at 0.95 must not read 0.946 as "0.95"
    return f"{r:.3f}" if math.isnan(lo) else f"{r:.3f} [{lo:.2f}, {hi:.2f}]"


def _episode_group(r: Row) -> Group:
    """A test row's group; the oracle plays the worlds, not a run's policy, so it has no
    recipe of its own (it is attached to the paper's runs only for their test seeds)."""
    policy = str(r["policy"])
    recipe = PAPER_RECIPE if policy == ORACLE_POLICY else recipe_of(r)
    return Group(str(r["model"]), int(r["sensors"]), policy, recipe=recipe)


def _mean(values: Iterable[float]) -> float:
    vals = list(values)
    return sum(vals) / len(vals) if vals else math.nan


def imitation_section(rep: Sink, exp: str, rows: list[Row]) -> list[str]:
    samples: dict[Group, list[float]] = defaultdict(list)
    pairs: dict[int, list[float]] = defaultdict(list)
    for r in rows:
        samples[Group(r["model"], int(r["sensors"]))].append(100.0 * r["test_acc"])
        pairs[int(r["sensors"])].append(r["pairs"])
    groups = sorted(samples, key=Group.sort_key)
    series = []
    for model in dict.fromkeys(g.model for g in groups):
        mine = sorted((g for g in groups if g.model == model), key=lambda g: g.sensors)
        points = [summarize(samples[g]) for g in mine]
        series.append(Series(model, [g.sensors for g in mine], [p.mean for p in points],
                             [p.lo for p in points], [p.hi for p in points]))
    out = [rep.plot(f"{exp}-imitation.png", curves_png(
        series, title=f"{exp}: imitation test accuracy, mean and 95% CI over seeds",
        xlabel="sensors", ylabel="test accuracy (%)", log2_x=True, markers=True,
        points=PAPER_POINTS.get(exp, []))), ""]
    datasets = ", ".join(f"{s}: {_span(p)}" for s, p in sorted(pairs.items()))
    out.append(f"Test accuracy on the held-out 20% of the user-play dataset; the unit is the "
               f"training seed (one run each). Pairs per sensor count: {datasets}. p-values "
               f"compare each model with NavHD at the same sensor count.")
    out.append("")
    ordered = sorted(groups, key=lambda g: (g.sensors, g.sort_key()))
    rows_md = []
    for sensors in dict.fromkeys(g.sensors for g in ordered):
        at = {g: samples[g] for g in ordered if g.sensors == sensors}
        for row in _comparison_rows(at, {g: Group(REFERENCE_MODEL, sensors) for g in at},
                                    {g: g.model for g in at}, 1,
                                    {g: _paper(exp, "test accuracy", g) for g in at}):
            rows_md.append([str(sensors), *row])
    head = ["sensors", "model", "n (seeds)", "mean test accuracy (%)", "95% CI",
            "Welch p vs NavHD", "Mann-Whitney p vs NavHD", "paper"]
    return out + _table(head, rows_md)


def firmware_section(rows: list[Row]) -> list[str]:
    out = ["Measured by `bench/bench_firmware.py` (instructions counted in the emulated "
           "Cortex-M4, one inference; cycles and energy estimated from them). One deterministic "
           "measurement per model, so no CI.", ""]
    body = []
    for r in sorted(rows, key=lambda r: Group(r["model"], 0).sort_key()):
        body.append([r["model"], _f(r["flash_bytes"] / 1000, 1), _f(r["paper_memory_kb"], 1),
                     _f(r["ram_bytes"] / 1000, 1), _f(r["stack_bytes"], 0),
                     _f(r["instructions"], 0), _f(r["cycles"] / 1000, 1),
                     _f(r["paper_cycles_k"], 1), _f(r["energy_uj"], 2),
                     _f(r["paper_energy_mj"], 1)])
    head = ["model", "flash (kB)", "paper memory (kB)", "RAM (kB)", "stack (B)", "instructions",
            "cycles (k)", "paper cycles (k)", "energy (µJ)", "paper energy (mJ)"]
    return out + _table(head, body)
