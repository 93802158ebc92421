"""Experiment specs: the shipped ones load, bad ones fail with a message naming the key, and a
spec expands into the runs, tests and commands the runner will start."""
from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml
from navhd_bringup.cli.train import parse_overrides
from navhd_bringup.experiments import schema
from navhd_bringup.experiments.plan import Pass, expand, load_with_sources
from navhd_bringup.experiments.spec import (
    SMOKE_EPISODES,
    SPECS_DIR,
    DQNStage,
    SpecError,
    available_specs,
    load_spec,
    parse_spec,
)
from navhd_bringup.experiments.units import DqnUnit, ImitationUnit, TestUnit, set_args

SHIPPED = ["early-exit", "fig4a", "fig4b", "fig4c", "fig4d", "fig5a", "fig5b", "robust",
           "robust-long", "table4"]

GOOD = {
    "name": "tiny", "title": "a tiny experiment", "figure": "Fig. 0",
    "stages": [
        {"kind": "dqn", "models": ["navhd", "dnn"], "seeds": [0, 1], "sensors": [8, 16],
         "episodes": 20, "eval_every": 10, "eval_episodes": 2, "set": {"lr": 3e-4},
         "model_set": {"dnn": {"dropout": 0.0}}},
        {"kind": "test", "name": "field", "episodes": 3, "profile": "field", "policy": "float"},
    ],
}


def broken(change) -> dict:
    raw = copy.deepcopy(GOOD)
    change(raw)
    return raw


def test_every_shipped_spec_loads_with_the_papers_protocol() -> None:
    assert available_specs() == SHIPPED
    for name in SHIPPED:
        assert load_spec(name).name == name
    fig4a = load_spec("fig4a").stages_of(DQNStage)[0]
    assert fig4a.models == ("navhd", "dnn", "reacthd")
    assert len(fig4a.seeds) >= 5
    assert (fig4a.episodes, fig4a.eval_every, fig4a.eval_episodes) == (10_000, 100, 10)
    assert fig4a.overrides == {}  # Table III: DQNConfig's defaults, untouched


@pytest.mark.parametrize("change, message", [
    (lambda r: r.update(colour="red"), "unknown keys ['colour']"),
    (lambda r: r.pop("title"), "missing keys ['title']"),
    (lambda r: r["stages"][0].update(model="navhd"), "unknown keys ['model']"),
    (lambda r: r["stages"][0].update(kind="ppo"), "kind must be one of"),
    (lambda r: r["stages"][0].update(models=["navhdd"]), "unknown model 'navhdd'"),
    (lambda r: r["stages"][0].update(models=["onlinehd"]), "unknown Q-learning model"),
    (lambda r: r["stages"][0].update(episodes=0), "episodes: must be an integer >= 1"),
    (lambda r: r["stages"][0].update(episodes=True), "episodes: must be an integer"),
    (lambda r: r["stages"][0].update(seeds=[0, 0]), "repeated values"),
    (lambda r: r["stages"][0].update(seeds=[-1]), "seeds: must be an integer >= 0"),
    (lambda r: r["stages"][0].update(sensors=[500]), "at most 128"),
    (lambda r: r["stages"][0].update(profile="moon"), "unknown profile 'moon'"),
    (lambda r: r["stages"][0].update(set={"lrr": 1e-3}), "lrr"),
    (lambda r: r["stages"][0].update(model_set={"reacthd": {}}), "not in models"),
    (lambda r: r["stages"][1].update(policy="firmware"), "policy firmware runs only"),
    (lambda r: r["stages"].append(dict(r["stages"][0], name="again")), "appears in stages"),
    (lambda r: r["stages"].append(dict(r["stages"][1], name="f2")), "same profile and policy"),
    (lambda r: r.update(stages=[]), "non-empty list"),
])
def test_bad_specs_fail_naming_the_key(change, message) -> None:
    raw = broken(change)
    with pytest.raises(SpecError) as info:
        parse_spec(raw, where="tiny.yaml")
    assert message in str(info.value)
    assert str(info.value).startswith("tiny.yaml")


def test_unknown_experiment_names_the_known_ones(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match="known: .*fig4a, fig4b, fig4c"):
        load_spec("fig9z")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed")
    with pytest.raises(SpecError, match="not valid YAML"):
        load_spec(bad)


def test_a_test_stage_on_an_unknown_experiment_fails(tmp_path: Path) -> None:
    spec_file = tmp_path / "tiny.yaml"
    spec_file.write_text(yaml.safe_dump(broken(lambda r: r["stages"][1].update(source="fig9z"))))
    with pytest.raises(SpecError, match="no experiment 'fig9z'"):
        load_with_sources([str(spec_file)])


def test_shrink_smoke_seeds_and_episode_cap() -> None:
    spec = parse_spec(GOOD)
    smoke = spec.shrink(smoke=True).stages[0]
    assert smoke.seeds == (0,) and smoke.episodes == min(20, SMOKE_EPISODES)
    assert smoke.overrides["learning_starts"] < 1000 and smoke.overrides["lr"] == 3e-4
    capped = spec.shrink(seeds=1, episodes=12).stages[0]
    assert capped.seeds == (0,) and capped.episodes == 12 and capped.eval_every == 10
    assert spec.shrink(episodes=99).stages[0].episodes == 20  # a cap never raises a target


def test_expansion_runs_tests_and_commands(tmp_path: Path) -> None:
    spec_file = tmp_path / "tiny.yaml"
    spec_file.write_text(yaml.safe_dump(GOOD))
    specs = load_with_sources([str(spec_file)])
    plan = expand(specs, ["tiny"], Pass(results=tmp_path / "r", episodes=15))
    dqn = [u for u in plan.units.values() if isinstance(u, DqnUnit)]
    tests = [u for u in plan.units.values() if isinstance(u, TestUnit)]
    assert [u.run for u in dqn] == ["navhd-s0", "navhd-s1", "navhd-d16-s0", "navhd-d16-s1",
                                    "dnn-s0", "dnn-s1", "dnn-d16-s0", "dnn-d16-s1"]
    assert all(u.target == 15 and u.goal == 20 for u in dqn)
    assert [t.source for t in tests] == dqn
    assert {t.eval_seed for t in tests} == {schema.TEST_SEED_BASE, schema.TEST_SEED_BASE + 1}
    cmd = dqn[6].command()  # dnn, 16 sensors, seed 0: a fresh run
    assert cmd[:3] == ["-m", "navhd_bringup", "train"]
    assert cmd[cmd.index("--sensors") + 1] == "16" and cmd[cmd.index("--episodes") + 1] == "15"
    settings = parse_overrides([cmd[i + 1] for i, a in enumerate(cmd) if a == "--set"])
    assert settings == {"lr": 3e-4, "dropout": 0.0}
    assert "--sensors" not in dqn[0].command()  # 8 = the robot's own layout


def test_tests_of_another_experiment_pull_in_its_runs(tmp_path: Path) -> None:
    specs = load_with_sources(["fig4b"])
    assert sorted(specs) == ["fig4a", "fig4b"]
    plan = expand(specs, ["fig4b"], Pass(results=tmp_path, smoke=True))
    tests = [u for u in plan.owned["fig4b"] if isinstance(u, TestUnit)]
    # field float: all three models; field firmware: navhd only; nominal: all three
    assert sorted((t.stage, t.run) for t in tests) == sorted(
        [("field-float", r) for r in ("navhd-s0", "dnn-s0", "reacthd-s0")]
        + [("field-firmware", "navhd-s0")]
        + [("nominal-float", r) for r in ("navhd-s0", "dnn-s0", "reacthd-s0")])
    assert all(t.source.experiment == "fig4a" and t.episodes_total == 2 for t in tests)
    assert "fig4a/dqn/navhd-s0" in plan.units and "fig4a" not in plan.owned


def test_imitation_expansion_shares_one_dataset(tmp_path: Path) -> None:
    plan = expand(load_with_sources(["fig5a"]), ["fig5a"], Pass(results=tmp_path))
    runs = [u for u in plan.units.values() if isinstance(u, ImitationUnit)]
    assert len(runs) == 3 * 5 * 6
    assert len({id(u.dataset) for u in runs}) == 1
    assert {u.sensors for u in runs} == {8, 16, 32, 64, 108, 128}


def test_set_values_round_trip_through_navhd_train() -> None:
    values = {"lr": 3e-4, "hidden": [512, 256], "fast_navhd": False, "n": 512, "name": "x"}
    args = set_args(values)
    assert parse_overrides(args[1::2]) == values


def test_spec_file_name_must_match() -> None:
    raw = yaml.safe_load((SPECS_DIR / "fig4a.yaml").read_text())
    raw["name"] = "fig4z"
    with pytest.raises(SpecError, match="differs from the file's name"):
        parse_spec(raw, path=SPECS_DIR / "fig4a.yaml")
