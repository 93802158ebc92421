"""Re-validated best.pt (recipe robust-rv, navhd_bringup.revalidate): the candidates kept, the
winner chosen on fresh worlds, kills survived, and training left bit for bit as robust's."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path

import pytest
import torch
import yaml
from navhd_bringup.recipes import get_recipe
from navhd_bringup.revalidate import (
    CANDIDATES,
    INDEX,
    REVALIDATION_SEED_OFFSET,
    Candidates,
    play,
)

from navhd.checkpoint import load_checkpoint

Navhd = Callable[..., str]


def _writer(path: Path) -> None:
    path.write_bytes(b"snapshot " + path.name.encode())


def _evaluations(run: Path) -> list[dict]:
    with (run / "metrics.csv").open(newline="") as f:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(f)]


def _row(episode: int, distance: float) -> dict:
    return {"episode": episode, "eval_distance_mean": distance}


def test_candidates_keep_the_k_best_with_ties_to_the_earlier_and_evict_files(
        tmp_path: Path) -> None:
    c = Candidates(tmp_path, keep=2)
    assert c.offer(_row(0, 1.0), _writer)
    assert c.offer(_row(10, 2.0), _writer)
    assert not c.offer(_row(20, 1.0), _writer)  # ties episode 0, which is earlier
    assert c.offer(_row(30, 3.0), _writer)      # evicts episode 0
    assert not c.offer(_row(30, 3.0), _writer)  # already kept
    folder = tmp_path / CANDIDATES
    assert sorted(p.name for p in folder.glob("*.pt")) == ["ep000010.pt", "ep000030.pt"]
    index = json.loads((folder / INDEX).read_text())["candidates"]
    assert [e["episode"] for e in index] == [30, 10]
    # a kill between a snapshot and the index: the stray file goes when the folder reopens
    (folder / "ep000040.pt").write_bytes(b"half")
    again = Candidates(tmp_path, keep=2)
    assert [e["episode"] for e in again.entries] == [30, 10]
    assert not (folder / "ep000040.pt").exists()
    # a resumed run repeats the episodes after its checkpoint
    again.drop_after(20)
    assert [e["episode"] for e in again.entries] == [10]
    assert not (folder / "ep000030.pt").exists()
    with pytest.raises(ValueError, match="revalidate_top"):
        Candidates(tmp_path / "x", keep=0)


def test_revalidate_picks_the_best_fresh_figure_not_the_best_first_one(tmp_path: Path) -> None:
    c = Candidates(tmp_path, keep=3)
    for ep, d in [(0, 3.0), (10, 2.0), (20, 1.0)]:
        c.offer(_row(ep, d), _writer)
    fresh = {"ep000000.pt": 1.5, "ep000010.pt": 2.5, "ep000020.pt": 2.5}
    best = c.revalidate(tmp_path, lambda p: {"distance_mean": fresh[p.name],
                                             "reward_mean": 0.0}, rule="r")
    assert best["episode"] == 10  # ties on the fresh figure go to the earlier episode
    assert (tmp_path / "best.pt").read_bytes() == b"snapshot ep000010.pt"
    on_disk = json.loads((tmp_path / "best.json").read_text())
    assert on_disk["rule"] == "r" and len(on_disk["candidates"]) == 3
    with pytest.raises(ValueError, match="no candidate"):
        Candidates(tmp_path / "empty", keep=1).revalidate(tmp_path, lambda p: {}, rule="r")


def test_robust_rv_trains_as_robust_and_keeps_the_revalidated_best(
        tmp_path: Path, navhd_cli: Navhd) -> None:
    common = ["--seed", "4", "--episodes", "50", "--eval-every", "10", "--eval-episodes", "3",
              "--no-progress", "--set", "learning_starts=200"]
    navhd_cli("train", "--recipe", "robust", "--out", str(tmp_path / "plain"), *common)
    navhd_cli("train", "--recipe", "robust-rv", "--out", str(tmp_path / "rv"), *common)
    plain, rv = tmp_path / "plain", tmp_path / "rv"
    # the same training: every evaluation (all but its wall time) and the last weights
    assert _evaluations(plain) == _evaluations(rv)
    last_plain = load_checkpoint(plain / "model.pt").build_model().state_dict()
    last_rv = load_checkpoint(rv / "model.pt").build_model().state_dict()
    assert all(torch.equal(last_plain[k], last_rv[k]) for k in last_plain)

    recipe = get_recipe("robust-rv")
    cfg = yaml.safe_load((rv / "config.yaml").read_text())
    best = json.loads((rv / "best.json").read_text())
    assert best["rule"] == cfg["recipe_settings"]["selection_rule"]
    assert "5 evaluations" in best["rule"] and "100 re-validation worlds" in best["rule"]
    played = best["candidates"]
    assert len(played) == recipe.revalidate_top  # of 6 evaluations (episodes 0, 10, ..., 50)
    assert best["revalidation_distance_mean"] == max(
        p["revalidation_distance_mean"] for p in played)
    # best.pt is the winner's snapshot, and plays as best.json says on the fresh worlds
    stats = play(rv / "best.pt", recipe.revalidate_episodes,
                 cfg["seed"] + REVALIDATION_SEED_OFFSET, cfg["env"], "randomized", None)
    assert stats["distance_mean"] == best["revalidation_distance_mean"]
    snapshot = load_checkpoint(rv / CANDIDATES / f"ep{best['episode']:06d}.pt")
    assert snapshot.extra["episode"] == best["episode"]
    assert load_checkpoint(rv / "best.pt").checksum == snapshot.checksum


def test_the_recipes_from_before_record_no_revalidation_setting() -> None:
    assert "revalidate_top" not in get_recipe("robust").to_dict()
    assert get_recipe("robust-rv").to_dict()["revalidate_top"] == 5


def test_an_extended_run_revalidates_over_all_its_evaluations(
        tmp_path: Path, navhd_cli: Navhd) -> None:
    run = tmp_path / "rv"
    common = ["--no-progress"]
    navhd_cli("train", "--recipe", "robust-rv", "--seed", "2", "--episodes", "20",
              "--eval-every", "10", "--eval-episodes", "2", "--set", "learning_starts=100",
              "--out", str(run), *common)
    first = json.loads((run / "best.json").read_text())
    assert len(first["candidates"]) == 3  # episodes 0, 10, 20: fewer than 5
    navhd_cli("train", "--resume", str(run), "--episodes", "70", *common)
    best = json.loads((run / "best.json").read_text())
    rows = _evaluations(run)
    assert [int(r["episode"]) for r in rows] == list(range(0, 80, 10))
    top = sorted(rows, key=lambda r: (-float(r["eval_distance_mean"]), int(r["episode"])))[:5]
    assert sorted(c["episode"] for c in best["candidates"]) == \
        sorted(int(r["episode"]) for r in top)
    kept = sorted(p.name for p in (run / CANDIDATES).glob("*.pt"))
    assert kept == sorted(f"ep{int(r['episode']):06d}.pt" for r in top)


def test_a_kill_after_model_pt_is_caught_up_on_resume(tmp_path: Path, navhd_cli: Navhd) -> None:
    """An evaluation writes model.pt, then best.pt and its candidate snapshot. A kill between
    them, recreated here by taking episode 20's best.pt and candidate back out, is caught up by
    the resume from model.pt's own weights (the run is not extended: nothing else trains)."""
    common = ["--seed", "2", "--episodes", "20", "--eval-every", "10", "--eval-episodes", "2",
              "--no-progress", "--set", "learning_starts=100"]
    plain, rv = tmp_path / "plain", tmp_path / "rv"
    navhd_cli("train", "--recipe", "robust", "--out", str(plain), *common)
    navhd_cli("train", "--recipe", "robust-rv", "--out", str(rv), *common)
    last = _evaluations(plain)[-1]
    assert int(last["episode"]) == 20
    # robust: best.json and best.pt as they were when episode 20's evaluation was the best yet
    (plain / "best.json").write_text(json.dumps(
        {"episode": 10, "eval_distance_mean": float(last["eval_distance_mean"]) - 1.0,
         "eval_reward_mean": 0.0, "rule": "the rule"}))
    (plain / "best.pt").write_bytes((rv / CANDIDATES / "ep000000.pt").read_bytes())
    # robust-rv: episode 20 not yet in the candidates (its file then is a stray, and goes)
    index = rv / CANDIDATES / INDEX
    kept = json.loads(index.read_text())
    kept["candidates"] = [e for e in kept["candidates"] if e["episode"] != 20]
    index.write_text(json.dumps(kept))

    navhd_cli("train", "--resume", str(plain), "--no-progress")
    navhd_cli("train", "--resume", str(rv), "--no-progress")
    best = json.loads((plain / "best.json").read_text())
    assert best["episode"] == 20
    assert best["eval_distance_mean"] == float(last["eval_distance_mean"])
    assert (plain / "best.pt").read_bytes() == (plain / "model.pt").read_bytes()
    revalidated = json.loads((rv / "best.json").read_text())
    assert sorted(c["episode"] for c in revalidated["candidates"]) == [0, 10, 20]
    assert (rv / CANDIDATES / "ep000020.pt").exists()
    assert [int(r["episode"]) for r in _evaluations(plain)] == [0, 10, 20]
