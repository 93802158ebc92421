"""What a unit decides from the files on disk (train, resume, extend, complete, conflict), and the
experiment CSVs rebuilt from them. The files are written here the way `navhd train` writes them;
test_experiment_resume.py runs the real thing end to end."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from navhd_bringup.experiments import schema
from navhd_bringup.experiments.csvfiles import write_tables
from navhd_bringup.experiments.plan import Pass, expand
from navhd_bringup.experiments.runs import read_rows, write_csv, write_json
from navhd_bringup.experiments.spec import parse_spec
from navhd_bringup.experiments.units import DqnUnit, RunConflict

SPEC = {"name": "tiny", "title": "t", "figure": "Fig. 0", "stages": [
    {"kind": "dqn", "models": ["navhd"], "seeds": [0, 1], "episodes": 30, "eval_every": 10,
     "eval_episodes": 2}]}
METRIC_COLUMNS = ["episode", "env_steps", "updates", "wall_s", "eval_reward_mean",
                  "eval_reward_std", "eval_distance_mean", "eval_distance_std",
                  "eval_collisions", "epsilon"]


def units(tmp_path: Path, episodes: int | None = None) -> list[DqnUnit]:
    spec = parse_spec(SPEC)
    plan = expand({"tiny": spec}, ["tiny"], Pass(results=tmp_path, episodes=episodes))
    return [u for u in plan.units.values() if isinstance(u, DqnUnit)]


def fake_run(unit: DqnUnit, config_episodes: int, evals: list[int], finished: bool) -> None:
    """A run folder as `navhd train` leaves it: config.yaml, metrics.csv, model.pt."""
    unit.dir.mkdir(parents=True, exist_ok=True)
    cfg = {**unit.expected_config(), "episodes": config_episodes, "resumes": 0}
    (unit.dir / "config.yaml").write_text(yaml.safe_dump(cfg))
    (unit.dir / "model.pt").write_bytes(b"checkpoint")
    write_csv(unit.metrics, METRIC_COLUMNS,
              [{"episode": e, "env_steps": 10 * e, "updates": e, "wall_s": e / 10,
                "eval_reward_mean": float(e), "eval_reward_std": 1.0,
                "eval_distance_mean": e / 100, "eval_distance_std": 0.0,
                "eval_collisions": 2, "epsilon": 0.9} for e in evals])
    if finished:
        write_json(unit.book_path, {"finished": evals[-1], "commands": ["python -m x"],
                                    "wall_s": 1.5, "status": "done"})


def test_a_half_written_last_row_is_not_read(tmp_path: Path) -> None:
    path = tmp_path / "m.csv"
    path.write_text("episode,wall_s\n0,0.1\n10,0.2\n20,0.")
    assert [r["episode"] for r in read_rows(path)] == ["0", "10"]
    with pytest.raises(ValueError, match="expected"):
        read_rows(path, ["episode", "reward"])


def test_fresh_complete_resume_and_extend(tmp_path: Path) -> None:
    a, b = units(tmp_path)
    assert a.needs_work() == "train" and a.status() == "pending"
    fake_run(a, 30, [0, 10, 20, 31], finished=True)
    assert a.needs_work() is None and a.status() == "done" and a.episodes_done() == 30
    fake_run(b, 30, [0, 10], finished=False)  # killed at episode ~15
    assert b.needs_work() == "resume" and b.status() == "partial"
    assert b.command()[3:] == ["--resume", str(b.dir), "--episodes", "30", "--no-progress"]
    # a row after the last checkpoint that the kill left: not finished, so resumed (train.py
    # drops that row when it resumes from the checkpoint)
    fake_run(b, 30, [0, 10, 20, 30], finished=False)
    assert b.needs_work() == "resume"


def test_a_capped_pass_then_the_full_target_extends(tmp_path: Path) -> None:
    a, _ = units(tmp_path, episodes=10)
    fake_run(a, 10, [0, 10], finished=True)
    assert a.needs_work() is None and a.status() == "partial"  # done for the pass, not the spec
    a_full, _ = units(tmp_path)
    assert a_full.needs_work() == "extend"
    assert a_full.command()[-3:] == ["--episodes", "30", "--no-progress"]


def test_runs_made_with_other_settings_are_never_mixed(tmp_path: Path) -> None:
    a, _ = units(tmp_path)
    fake_run(a, 30, [0, 10], finished=False)
    cfg = yaml.safe_load((a.dir / "config.yaml").read_text())
    cfg["eval_every"] = 50
    (a.dir / "config.yaml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(RunConflict, match="eval_every: 50 there, 10 in the spec"):
        a.check()


def test_tables_are_sorted_whatever_the_order_runs_ended(tmp_path: Path) -> None:
    a, b = units(tmp_path)
    fake_run(b, 30, [0, 10, 20, 30], finished=True)
    fake_run(a, 30, [0, 10], finished=False)
    exp_dir = tmp_path / "tiny"
    write_tables(exp_dir, [b, a])
    first = {p.name: p.read_bytes() for p in exp_dir.glob("*.csv")}
    write_tables(exp_dir, [a, b])
    assert {p.name: p.read_bytes() for p in exp_dir.glob("*.csv")} == first
    curves = read_rows(exp_dir / schema.CURVES, schema.CURVES_COLUMNS)
    assert [(r["run"], r["episode"]) for r in curves] == [
        ("navhd-s0", "0"), ("navhd-s0", "10"),
        ("navhd-s1", "0"), ("navhd-s1", "10"), ("navhd-s1", "20"), ("navhd-s1", "30")]
    runs = read_rows(exp_dir / schema.RUNS, schema.RUNS_COLUMNS)
    assert [(r["run"], r["status"]) for r in runs] == [("navhd-s0", "partial"),
                                                       ("navhd-s1", "done")]
    assert runs[1]["command"] == "python -m x" and runs[1]["wall_s"] == "1.5"


def test_a_trainer_setting_added_since_counts_at_its_default_only(tmp_path: Path) -> None:
    """A run trained before DQNConfig gained n_step (its config has no such key) is the same
    run; one whose config holds another value, or a setting unknown today, is not."""
    a, _ = units(tmp_path)
    fake_run(a, 30, [0, 10], finished=False)
    path = a.dir / "config.yaml"
    cfg = yaml.safe_load(path.read_text())
    del cfg["trainer"]["n_step"]
    path.write_text(yaml.safe_dump(cfg))
    a.check()  # no conflict: the run is resumable and extendable
    cfg["trainer"]["n_step"] = 3
    path.write_text(yaml.safe_dump(cfg))
    with pytest.raises(RunConflict, match="'n_step': 3"):
        a.check()
    del cfg["trainer"]["n_step"]
    cfg["trainer"]["prefix_weight"] = 0.0  # a setting that no longer exists
    path.write_text(yaml.safe_dump(cfg))
    with pytest.raises(RunConflict, match="prefix_weight"):
        a.check()
