"""Issue 15's machinery: `navhd train --recipe`, best.pt, the robust spec, the oracle as a test
policy, and a tiny robust training that must beat its own start in a held-out world."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml
from navhd_bringup.experiments import schema, worker
from navhd_bringup.experiments.plan import Pass, expand, load_with_sources
from navhd_bringup.experiments.spec import (
    DQNStage,
    SpecError,
    TestStage,
    load_spec,
    parse_spec,
    run_id,
)
from navhd_bringup.experiments.units import DqnUnit, TestUnit
from navhd_bringup.experiments.worker import float_episodes
from navhd_bringup.recipes import SELECTION_RULE

# The commands run in this process (conftest.py's navhd_cli): their subject is what they write,
# not their process (test_experiment_*.py start real ones).
Navhd = Callable[..., str]


def _mean_distance(checkpoint: Path, profile: str, episodes: int, seed: int) -> float:
    return float(np.mean([s.distance for s in float_episodes(checkpoint, profile, episodes,
                                                             seed)]))


def test_tiny_robust_training_beats_its_own_start_in_a_heldout_world(
        tmp_path: Path, navhd_cli: Navhd) -> None:
    # The start: the same seed's untrained model (episode 0 is the run's first checkpoint).
    common = ["--seed", "1", "--eval-every", "25", "--eval-episodes", "10", "--no-progress",
              "--set", "learning_starts=500"]
    navhd_cli("train", "--recipe", "robust", "--episodes", "0", "--out",
              str(tmp_path / "start"), *common)
    navhd_cli("train", "--recipe", "robust", "--episodes", "150", "--out", str(tmp_path / "run"),
              *common)
    run = tmp_path / "run"
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    assert cfg["recipe"] == "robust" and cfg["profile"] == cfg["eval_profile"] == "randomized"
    assert cfg["recipe_settings"]["selection_rule"] == SELECTION_RULE
    best = json.loads((run / "best.json").read_text())
    rows = (run / "metrics.csv").read_text().splitlines()[1:]
    distances = [float(r.split(",")[6]) for r in rows]
    assert best["eval_distance_mean"] == max(distances)  # the rule, as declared
    assert best["episode"] == int(rows[distances.index(max(distances))].split(",")[0])
    # held-out world, test seeds: neither training (seed 1) nor validation (10_001) saw them
    seed = schema.TEST_SEED_BASE + 1
    start = _mean_distance(tmp_path / "start" / "model.pt", "heldout-wide", 20, seed)
    trained = _mean_distance(run / "best.pt", "heldout-wide", 20, seed)
    assert trained > 1.5 * start, (start, trained)


def test_paper_recipe_is_the_default_and_keeps_no_best(tmp_path: Path, navhd_cli: Navhd) -> None:
    navhd_cli("train", "--episodes", "2", "--eval-every", "1", "--eval-episodes", "1",
          "--no-progress", "--set", "learning_starts=32", "--out", str(tmp_path / "p"))
    cfg = yaml.safe_load((tmp_path / "p" / "config.yaml").read_text())
    assert (cfg["recipe"], cfg["profile"], cfg["eval_profile"]) == ("paper", "nominal", "nominal")
    assert cfg["trainer"]["eps_decay"] == 0.999  # Table III untouched
    assert not (tmp_path / "p" / "best.pt").exists()


def test_robust_spec_plans_both_recipes_and_one_oracle_per_seed(tmp_path: Path) -> None:
    spec = load_spec("robust")
    dqn = spec.stages_of(DQNStage)
    assert [(s.recipe, s.models, len(s.seeds)) for s in dqn] == [
        ("paper", ("navhd", "dnn"), 5), ("robust", ("navhd", "dnn"), 5)]
    assert dqn[1].profile == "randomized"
    profiles = {s.profile for s in spec.stages_of(TestStage)}
    assert profiles == {"nominal", "field", "heldout-wide", "heldout-tight", "heldout-fast",
                        "heldout-crowd"}
    plan = expand(load_with_sources(["robust"]), ["robust"], Pass(results=tmp_path))
    tests = [u for u in plan.units.values() if isinstance(u, TestUnit)]
    oracle = [u for u in tests if u.spec_stage.policy == "oracle"]
    assert len(oracle) == 6 * 5 and all(u.source.run == f"navhd-s{u.source.seed}"
                                        for u in oracle)
    robust_runs = [u for u in plan.units.values()
                   if isinstance(u, DqnUnit) and u.spec_stage.recipe == "robust"]
    assert sorted(u.run for u in robust_runs)[:2] == ["dnn-robust-s0", "dnn-robust-s1"]
    assert "--recipe" in robust_runs[0].command()
    robust_test = next(u for u in tests if u.source.spec_stage.recipe == "robust")
    assert robust_test.command()[robust_test.command().index("--checkpoint") + 1].endswith(
        "best.pt")
    paper_test = next(u for u in tests if u.source.spec_stage.recipe == "paper")
    assert paper_test.command()[paper_test.command().index("--checkpoint") + 1].endswith(
        "model.pt")


def test_a_paper_run_from_before_recipes_still_matches(tmp_path: Path) -> None:
    plan = expand(load_with_sources(["robust"]), ["robust"], Pass(results=tmp_path))
    unit = next(u for u in plan.units.values() if isinstance(u, DqnUnit) and u.run == "navhd-s0")
    unit.dir.mkdir(parents=True)
    old = unit.expected_config()  # a paper stage expects no "recipe" key: runs from before
    (unit.dir / "config.yaml").write_text(yaml.safe_dump(old))
    unit.check()  # no RunConflict


def test_recipe_and_recipes_keys_are_checked() -> None:
    base = {"name": "r", "title": "t", "figure": "f", "stages": [
        {"kind": "dqn", "models": ["navhd"], "seeds": [0], "episodes": 1, "eval_every": 1,
         "eval_episodes": 1, "recipe": "fancy"}]}
    with pytest.raises(SpecError, match="unknown recipe 'fancy'"):
        parse_spec(base)
    base["stages"][0]["recipe"] = "robust"
    base["stages"].append({"kind": "test", "episodes": 1, "profile": "field",
                           "policy": "oracle", "recipes": "paper"})
    with pytest.raises(SpecError, match="recipes must be a non-empty list"):
        parse_spec(base)


def test_a_variant_names_its_runs_and_is_checked() -> None:
    stage = {"kind": "dqn", "models": ["navhd"], "seeds": [0], "episodes": 1, "eval_every": 1,
             "eval_episodes": 1, "recipe": "robust"}
    spec = parse_spec({"name": "v", "title": "t", "figure": "f", "stages": [
        {**stage, "name": "a"}, {**stage, "name": "b", "variant": "adv44"}]})
    assert [run_id("navhd", 8, 0, s.recipe, s.variant) for s in spec.stages_of(DQNStage)] == [
        "navhd-robust-s0", "navhd-robust-adv44-s0"]
    for bad in ("s3", "d108", "Adv", "a-b", "", 7, "mix"):  # robust + mix is robust-mix's
        raw = {"name": "v", "title": "t", "figure": "f", "stages": [
            {**stage, "variant": bad}, {**stage, "name": "b", "variant": "other"}]}
        if bad == "":
            parse_spec(raw)  # no variant: the recipe's plain runs
            continue
        with pytest.raises(SpecError, match="variant"):
            parse_spec(raw)
    with pytest.raises(SpecError, match="appears in stages"):  # the same variant twice
        parse_spec({"name": "v", "title": "t", "figure": "f", "stages": [
            {**stage, "variant": "x"}, {**stage, "name": "b", "variant": "x"}]})


def test_oracle_as_a_test_policy_and_an_eval_baseline(tmp_path: Path, navhd_cli: Navhd) -> None:
    out = tmp_path / "o.csv"
    assert worker.main(["test", "--checkpoint", "unused.pt", "--experiment", "x",
                        "--run", "navhd-s0", "--model", "navhd", "--seed", "0",
                        "--sensors", "8", "--train-episodes", "0", "--train-profile", "nominal",
                        "--profile", "heldout-fast", "--policy", "oracle", "--episodes", "2",
                        "--eval-seed", "500000", "--out", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0].split(",") == schema.EPISODES_COLUMNS and len(lines) == 3
    assert all(",oracle," in line for line in lines[1:])
    res = json.loads(navhd_cli("eval", "--policy", "oracle", "--episodes", "2", "--seed", "3",
                               "--profile", "heldout-tight", "--oracle-horizon", "6"))
    assert res["model"] == "oracle" and res["episodes"] == 2 and res["oracle"]["horizon"] == 6
    assert res["wall_ms_per_step"] > 0
