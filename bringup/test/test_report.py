"""`navhd report` over synthetic experiment CSVs (seeded, written to tmp_path): what RESULTS.md
says, that it regenerates byte for byte (Markdown and PNGs), and `--check`."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from navhd_bringup.cli import main
from navhd_bringup.experiments import schema
from navhd_bringup.experiments.report import build_report, stale_files

SEEDS = [0, 1, 2, 3, 4]
# final evaluation reward level per model; NavHD clearly above, ReactHD close to DNN
LEVEL = {"navhd": 400.0, "dnn": 200.0, "reacthd": 220.0, "dnn-qual": 240.0, "ldc": 300.0}


def _write(path: Path, columns: list[str], rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def _curves(exp: str, models: list[str], episodes: dict[str, int], rng,
            sensors: int = 8) -> list[dict]:
    rows = []
    for model in models:
        for seed in SEEDS:
            for ep in range(100, episodes.get(model, 1000) + 1, 100):
                reward = LEVEL[model] * ep / 1000 * (8 / sensors) ** 0.2 + rng.normal(0, 20)
                rows.append({
                    "experiment": exp, "run": f"{model}-d{sensors}-s{seed}", "model": model,
                    "seed": seed, "sensors": sensors, "profile": "nominal", "episode": ep,
                    "env_steps": ep * 50,
                    "updates": ep * 40, "wall_s": ep * 0.5, "eval_reward_mean": f"{reward:.3f}",
                    "eval_reward_std": 50.0, "eval_distance_mean": f"{reward / 100:.3f}",
                    "eval_distance_std": 0.5, "eval_collisions": 3, "epsilon": 0.1})
    return rows


def _runs(exp: str, runs: list[str], stage: str, status: str = "done",
          out: str = "results") -> list[dict]:
    return [{"experiment": exp, "run": run, "stage": stage, "status": status,
             "wall_s": 100.0 + 10 * i,
             "command": f"/opt/venv/bin/python -m navhd_bringup train --out {out}/{exp}/{run}"}
            for i, run in enumerate(runs)]


def make_results(root: Path) -> Path:
    """results/ with fig4a (complete), fig4b (test episodes), fig4c (partial, no NavHD of its
    own), fig5a (imitation, no runs.csv), fig5b (8 against 108 sensors), table4; fig4d not
    run."""
    rng = np.random.default_rng(2024)
    res = root / "results"
    _write(res / "fig4a" / schema.CURVES, schema.CURVES_COLUMNS,
           _curves("fig4a", ["navhd", "dnn", "reacthd"], {}, rng))
    _write(res / "fig4a" / schema.RUNS, schema.RUNS_COLUMNS,
           _runs("fig4a", [f"{m}-s{s}" for m in ["navhd", "dnn", "reacthd"] for s in SEEDS],
                 "dqn"))

    episodes = []
    for model, policy, profile, dist in [("navhd", "float", "nominal", 6.0),
                                         ("navhd", "float", "field", 4.0),
                                         ("navhd", "firmware", "field", 3.9),
                                         ("dnn", "float", "nominal", 3.0),
                                         ("dnn", "float", "field", 1.0),
                                         ("reacthd", "float", "nominal", 3.5),
                                         ("reacthd", "float", "field", 1.5)]:
        for seed in SEEDS:
            for k in range(10):
                d = max(0.0, dist + rng.normal(0, 0.8))
                episodes.append({
                    "experiment": "fig4b", "run": f"{model}-s{seed}", "model": model,
                    "seed": seed, "sensors": 8, "train_episodes": 1000,
                    "train_profile": "nominal", "eval_profile": profile, "policy": policy,
                    "eval_seed": schema.TEST_SEED_BASE + seed, "episode": k,
                    "reward": f"{d * 40 - 100:.2f}", "distance": f"{d:.3f}",
                    "collision": int(d < 6.5), "length": int(d * 30)})
    _write(res / "fig4b" / schema.EPISODES, schema.EPISODES_COLUMNS, episodes)
    _write(res / "fig4b" / schema.RUNS, schema.RUNS_COLUMNS,
           _runs("fig4b", ["navhd-s0", "dnn-s0"], "test-field", out="/elsewhere"))

    # fig4c: dnn-qual stopped at 500 episodes, ldc at 1000: a partial grid
    _write(res / "fig4c" / schema.CURVES, schema.CURVES_COLUMNS,
           _curves("fig4c", ["dnn-qual", "ldc"], {"dnn-qual": 500}, rng))
    _write(res / "fig4c" / schema.RUNS, schema.RUNS_COLUMNS,
           _runs("fig4c", ["dnn-qual-s0", "ldc-s0"], "dqn", status="running",
                 out=str(res.resolve())))

    _write(res / "fig5b" / schema.CURVES, schema.CURVES_COLUMNS,
           _curves("fig5b", ["navhd"], {}, rng) + _curves("fig5b", ["navhd"], {}, rng, 108))

    imitation = []
    for model, base in [("navhd", 0.63), ("dnn", 0.60), ("reacthd", 0.50)]:
        for sensors in [8, 108]:
            for seed in SEEDS:
                acc = base + (0.05 if sensors == 108 else 0) + rng.normal(0, 0.01)
                imitation.append({
                    "experiment": "fig5a", "run": f"{model}-d{sensors}-s{seed}", "model": model,
                    "seed": seed, "sensors": sensors, "dataset": f"userplay-d{sensors}.npz",
                    "pairs": 1800, "epochs": 40, "train_acc": acc + 0.05, "val_acc": acc,
                    "test_acc": f"{acc:.4f}", "wall_s": 12.0})
    _write(res / "fig5a" / schema.IMITATION, schema.IMITATION_COLUMNS, imitation)

    _write(res / "table4" / schema.FIRMWARE, schema.FIRMWARE_COLUMNS, [
        {"model": "navhd", "flash_bytes": 10240, "ram_bytes": 4096, "stack_bytes": 512,
         "instructions": 3000, "cycles": 3500, "energy_uj": 2.13, "paper_memory_kb": 10.2,
         "paper_cycles_k": 0.9, "paper_energy_mj": 1.1},
        {"model": "dnn", "flash_bytes": 263800, "ram_bytes": 8192, "stack_bytes": 900,
         "instructions": 50000, "cycles": 60000, "energy_uj": 36.5, "paper_memory_kb": 263.8,
         "paper_cycles_k": 2.9, "paper_energy_mj": 3.4}])
    return res


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    res = make_results(root)
    notes = root / "docs" / "results" / "notes"
    notes.mkdir(parents=True)
    (notes / "fig4c.md").write_text("NavHD does not beat LDC here because of a made-up reason.\n")
    out = root / "docs" / "RESULTS.md"
    files = build_report(res, out, specs=root / "no-specs")
    return root, res, out, files


def _section(text: str, exp: str) -> str:
    start = text.index(f"\n## {exp}:")
    end = text.find("\n## ", start + 1)
    return text[start:] if end < 0 else text[start:end]


def _row(section: str, first_cell: str) -> list[str]:
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[0] == first_cell:
            return cells
    raise AssertionError(f"no table row {first_cell!r} in:\n{section}")


def test_every_figure_is_reported_or_said_not_run(report):
    root, _, out, files = report
    text = files[out].decode()
    for exp in ["fig4a", "fig4b", "fig4c", "fig5a", "fig5b", "table4"]:
        assert f"Produced by `navhd experiment {exp}`" in _section(text, exp)
        assert "not run yet" not in _section(text, exp)
    assert "not run yet: `navhd experiment fig4d`" in _section(text, "fig4d")
    assert "No runs.csv" in _section(text, "fig5a") and "Partial" not in _section(text, "fig5a")
    assert f"{schema.TEST_SEED_BASE} + s" in text and "last checkpoint" in text
    assert str(root) not in text and "/opt/venv" not in text
    plots = sorted(p.name for p in files if p.suffix == ".png")
    assert plots == ["fig4a-curves.png", "fig4b-episodes.png", "fig4c-curves.png",
                     "fig5a-imitation.png", "fig5b-curves.png"]
    for name in plots:
        assert f"](results/{name})" in text


def test_fig4a_headline_numbers_are_the_per_seed_final_evaluations(report):
    _, res, out, files = report
    sec = _section(files[out].decode(), "fig4a")
    with (res / "fig4a" / schema.CURVES).open() as f:
        final = [float(r["eval_reward_mean"]) for r in csv.DictReader(f)
                 if r["model"] == "dnn" and r["episode"] == "1000"]  # the last evaluation
    assert len(final) == len(SEEDS)
    navhd, dnn = _row(sec, "navhd"), _row(sec, "dnn")
    assert dnn[1] == "5" and dnn[2] == f"{np.mean(final):.1f}"
    lo, hi = (float(v) for v in dnn[3].strip("[]").split(","))
    assert lo < np.mean(final) < hi
    assert navhd[4] == "(reference)"
    # NavHD at 400 against DNN at 200 with noise 20: both tests must find it
    assert float(dnn[4].lstrip("<")) < 0.01 and float(dnn[5].lstrip("<")) < 0.05
    assert "about 2x DNN and ReactHD" in navhd[-1]
    wall = sum(100 + 10 * i for i in range(15))  # _runs: 15 run stages
    assert "episode 1000" in sec and f"Wall time: {wall // 60} min {wall % 60:02d} s" in sec


def test_fig4b_uses_seeds_as_the_unit_and_lists_episodes(report):
    _, _, out, files = report
    sec = _section(files[out].decode(), "fig4b")
    field = sec[sec.index("**field, distance (m)**"):]
    fw = _row(field, "navhd, firmware in the loop")
    assert fw[1] == "5" and fw[6] == "50"  # 5 seeds, 50 episodes
    dnn = _row(field, "dnn")
    assert float(dnn[2]) < 1.6 and dnn[4] == "<0.001"
    assert "real robot: several of 10 trials past 6 m" in _row(field, "navhd")[-1]
    # the firmware barely differs from the float model it was quantized from
    assert float(fw[4]) > 0.05
    assert "Partial" not in sec  # every run stage in its runs.csv is done
    assert "/elsewhere" not in sec and "One run of each stage" not in sec


def test_partial_grid_is_compared_at_the_episode_every_run_reached(report):
    _, _, out, files = report
    sec = _section(files[out].decode(), "fig4c")
    assert "Partial" in sec
    assert "at episode 500" in sec and "runs reached 500-1000" in sec
    assert "NavHD's runs are fig4a's" in sec
    assert _row(sec, "navhd (from fig4a)")[4] == "(reference)"
    assert _row(sec, "dnn-qual")[6] == "500"
    assert "`python -m navhd_bringup train --out results/fig4c/dnn-qual-s0`" in sec
    assert "2 running" in sec
    assert "NavHD does not beat LDC here because of a made-up reason." in sec


def test_sensor_counts_are_told_apart_and_8_is_the_reference(report):
    _, _, out, files = report
    sec = _section(files[out].decode(), "fig5b")
    assert _row(sec, "navhd (8 sensors)")[4] == "(reference)"
    row = _row(sec, "navhd (108 sensors)")
    assert row[1] == "5" and "converges lower" in row[-1]


def test_fig5a_and_table4_put_the_paper_beside_ours(report):
    _, _, out, files = report
    text = files[out].decode()
    fig5a = _section(text, "fig5a")
    row = _row(fig5a, "8")
    assert row[1] == "navhd" and row[-1] == "63.39% (ours-opt)"
    table4 = _section(text, "table4")
    assert _row(table4, "dnn")[1:3] == ["263.8", "263.8"]
    assert _row(table4, "navhd")[-2:] == ["2.13", "1.1"]


def test_regenerates_byte_for_byte_and_pngs_are_small(report, tmp_path):
    root, res, out, first = report
    again = build_report(res, out, specs=root / "no-specs")
    assert sorted(again) == sorted(first)
    for path, data in first.items():
        assert again[path] == data, path
        if path.suffix == ".png":
            assert data.startswith(b"\x89PNG") and len(data) < 150_000, path
            assert b"Software" not in data and b"matplotlib" not in data


def test_cli_writes_then_check_passes_and_catches_a_changed_csv(tmp_path, capsys):
    res = make_results(tmp_path)
    out = tmp_path / "docs" / "RESULTS.md"
    args = ["report", "--results", str(res), "--out", str(out), "--specs", str(tmp_path)]
    assert main(args + ["--check"]) == 1  # nothing written yet
    assert main(args) == 0
    written = {p: p.read_bytes() for p in (tmp_path / "docs").rglob("*") if p.is_file()}
    assert out in written and len(written) == 6
    assert main(args + ["--check"]) == 0
    assert main(args) == 0
    assert {p: p.read_bytes() for p in written} == written

    with (res / "fig4a" / schema.CURVES).open("a") as f:
        f.write("fig4a,navhd-s0,navhd,0,8,nominal,1100\n")
    capsys.readouterr()
    assert main(args + ["--check"]) == 2  # a truncated row: a clear error, not a report
    assert "curves.csv" in capsys.readouterr().err


def test_check_detects_a_stale_plot(tmp_path, capsys):
    res = make_results(tmp_path)
    out = tmp_path / "RESULTS.md"
    args = ["report", "--results", str(res), "--out", str(out), "--specs", str(tmp_path)]
    assert main(args) == 0
    with (res / "fig5a" / schema.IMITATION).open("a") as f:
        f.write("fig5a,ldc-d8-s0,ldc,0,8,userplay-d8.npz,1800,40,0.7,0.6,0.61,12.0\n")
    capsys.readouterr()
    assert main(args + ["--check"]) == 1
    err = capsys.readouterr().err
    assert "fig5a-imitation.png" in err and "RESULTS.md" in err


def test_a_csv_off_the_schema_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "results" / "fig4a" / schema.CURVES
    bad.parent.mkdir(parents=True)
    bad.write_text("experiment,run,model\nfig4a,navhd-s0,navhd\n")
    code = main(["report", "--results", str(tmp_path / "results"),
                 "--out", str(tmp_path / "R.md")])
    assert code == 2
    err = capsys.readouterr().err
    assert "curves.csv" in err and "schema" in err


def test_empty_results_report_every_experiment_as_not_run(tmp_path):
    files = build_report(tmp_path / "nothing", tmp_path / "R.md", specs=tmp_path)
    text = files[tmp_path / "R.md"].decode()
    assert list(files) == [tmp_path / "R.md"]
    for exp in ["fig4a", "fig4b", "fig4c", "fig4d", "fig5a", "fig5b", "table4"]:
        assert f"not run yet: `navhd experiment {exp}`" in text


def test_titles_come_from_the_spec_when_there_is_one(tmp_path):
    (tmp_path / "fig4a.yaml").write_text("name: fig4a\ntitle: My curves\nfigure: Fig. 4a\n")
    text = build_report(tmp_path / "none", tmp_path / "R.md", specs=tmp_path)[
        tmp_path / "R.md"].decode()
    assert "## fig4a: My curves" in text and "(#fig4a-my-curves)" in text


def test_a_plot_no_longer_made_is_stale_and_removed(tmp_path, capsys):
    res = make_results(tmp_path)
    out = tmp_path / "RESULTS.md"
    args = ["report", "--results", str(res), "--out", str(out), "--specs", str(tmp_path)]
    assert main(args) == 0
    (res / "fig5b" / schema.CURVES).unlink()
    capsys.readouterr()
    assert main(args + ["--check"]) == 1
    assert "fig5b-curves.png" in capsys.readouterr().err
    assert main(args) == 0
    assert not (tmp_path / "results" / "fig5b-curves.png").exists()
    assert (tmp_path / "results" / "fig5a-imitation.png").exists()
    assert main(args + ["--check"]) == 0


REPO = Path(__file__).resolve().parents[2]


def test_the_committed_results_md_is_what_navhd_report_writes():
    out = REPO / "docs" / "RESULTS.md"
    files = build_report(REPO / "results", out)
    stale = stale_files(files, out)
    assert not stale, f"stale: {[str(p.relative_to(REPO)) for p in stale]}; run `navhd report`"


def test_recipe_is_read_from_the_run_id():
    from navhd_bringup.experiments.sections import recipe_of

    for run, model, recipe in [("navhd-s0", "navhd", "paper"),
                               ("navhd-d108-s3", "navhd", "paper"),
                               ("navhd-robust-s2", "navhd", "robust"),
                               ("navhd-robust-adv44-s7", "navhd", "robust-adv44"),
                               ("navhd-robust-mix-s2", "navhd", "robust-mix"),
                               ("navhd-robust-select-d108-s0", "navhd", "robust-select"),
                               ("dnn-qual-robust-d108-s1", "dnn-qual", "robust"),
                               ("navhd-notrig-s4", "navhd-notrig", "paper")]:
        assert recipe_of({"run": run, "model": model}) == recipe, run


def test_recipes_get_their_own_rows_and_the_oracle_is_the_ceiling(tmp_path):
    """The robust spec trains the same models under two recipes: pooling them would make each
    seed count twice; the oracle's distance is the ceiling each row is given a fraction of."""
    rng = np.random.default_rng(7)
    res = tmp_path / "results"
    curves = _curves("robust", ["navhd"], {}, rng)
    for r in _curves("robust", ["navhd"], {}, rng):
        curves.append({**r, "run": r["run"].replace("navhd-", "navhd-robust-"),
                       "eval_reward_mean": float(r["eval_reward_mean"]) + 300})
    _write(res / "robust" / schema.CURVES, schema.CURVES_COLUMNS, curves)
    episodes = []
    for run, policy, dist in [("navhd-s{}", "float", 2.0), ("navhd-robust-s{}", "float", 3.0),
                              ("navhd-s{}", "oracle", 8.0)]:
        for seed in SEEDS:
            for k in range(4):
                episodes.append({
                    "experiment": "robust", "run": run.format(seed), "model": "navhd",
                    "seed": seed, "sensors": 8, "train_episodes": 1000,
                    "train_profile": "nominal", "eval_profile": "field", "policy": policy,
                    "eval_seed": schema.TEST_SEED_BASE + seed, "episode": k,
                    "reward": "0.0", "distance": f"{dist:.3f}", "collision": 1, "length": 9})
    _write(res / "robust" / schema.EPISODES, schema.EPISODES_COLUMNS, episodes)
    out = tmp_path / "RESULTS.md"
    files = build_report(res, out, specs=tmp_path / "no-specs")
    section = _section(files[out].decode(), "robust")
    paper = _row(section, "navhd, paper recipe")
    robust = _row(section, "navhd, robust recipe")
    assert paper[1] == robust[1] == str(len(SEEDS)) and paper[4] == "(reference)"
    assert float(robust[2]) > float(paper[2]) + 200  # the curves' headline, not pooled
    field = section[section.index("**field, distance (m)**"):]
    assert "of the oracle's" in field.splitlines()[2]
    oracle = _row(field, "oracle (full state, searches with the simulator)")
    assert oracle[2] == "8.00" and oracle[-2] == "1.00"
    assert _row(field, "navhd, paper recipe")[-2] == "0.25"
    assert _row(field, "navhd, robust recipe")[-2] == "0.38"
    # the ratio to the reference keeps three decimals, so a 0.95 gate never reads a rounded 0.946
    head = [c.strip() for c in field.splitlines()[2].strip("|").split("|")]
    ratio = head.index("ratio to the reference [95% CI]")
    assert _row(field, "navhd, robust recipe")[ratio] == "1.500 [1.50, 1.50]"
