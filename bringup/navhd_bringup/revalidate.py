"""Re-validation of a run's best evaluations: best.pt from more validation worlds than training
evaluates on (recipes with `revalidate_top`, navhd_bringup.recipes).

Why: the robust recipe keeps the evaluation with the highest 20-episode validation mean. One
episode's distance varies about as much as its mean (coefficient of variation ~1), so that mean
is +-20% noise, as large as the differences between a run's checkpoints near its peak, and the
maximum over 30 evaluations picks noise about as often as a better policy
(docs/EARLY_TERMINATION.md). Here the K best evaluations by that mean keep a slim snapshot
(weights, hyperparameters, layout: no replay, no optimizer) under `candidates/`; once training
ends each is played on M fresh validation worlds (seeds seed + REVALIDATION_SEED_OFFSET: never a
training seed, an in-training validation seed or a test seed), and best.pt := the candidate with
the highest mean distance there (ties: the earlier episode). No test episode is consulted.

Training itself is untouched: the snapshots are written after the evaluation and read nothing
from the trainer's random state, so a run trains bit for bit as the same seed under `robust`.
"""
from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

REVALIDATION_SEED_OFFSET = 20_000
CANDIDATES = "candidates"
INDEX = "candidates.json"


def revalidation_rule(top: int, episodes: int) -> str:
    return (f"best.pt = of the {top} evaluations with the highest eval_distance_mean on the "
            f"validation worlds (ties: the earlier one, episode 0 included), the one with the "
            f"highest mean distance on {episodes} re-validation worlds (seed + "
            f"{REVALIDATION_SEED_OFFSET}; ties: the earlier one)")


def _rank(entry: dict[str, Any]) -> tuple[float, int]:
    return (-float(entry["eval_distance_mean"]), int(entry["episode"]))


class Candidates:
    """The K best evaluations of one run, each with its snapshot file, kept consistent on disk
    through kills: the index is rewritten atomically after the files it names exist, and a file
    it does not name (a kill between the two) is deleted when the folder is next opened."""

    def __init__(self, out: Path, keep: int):
        if keep < 1:
            raise ValueError(f"revalidate_top must be >= 1, got {keep}")
        self.folder = out / CANDIDATES
        self.keep = keep
        self.folder.mkdir(parents=True, exist_ok=True)
        index = self.folder / INDEX
        entries = json.loads(index.read_text())["candidates"] if index.exists() else []
        self.entries = [e for e in entries if (self.folder / e["file"]).exists()]
        named = {e["file"] for e in self.entries} | {INDEX}
        for path in self.folder.iterdir():
            if path.name not in named:
                path.unlink()

    def drop_after(self, episode: int) -> None:
        """A resumed run repeats the episodes after its checkpoint: their candidates go."""
        stale = [e for e in self.entries if int(e["episode"]) > episode]
        self.entries = [e for e in self.entries if int(e["episode"]) <= episode]
        self._write()
        for e in stale:
            (self.folder / e["file"]).unlink(missing_ok=True)

    def offer(self, row: dict[str, Any], snapshot: Callable[[Path], None]) -> bool:
        """Keep this evaluation if it is among the K best so far; `snapshot(path)` writes its
        model. Offering an episode already kept does nothing."""
        episode = int(row["episode"])
        if any(int(e["episode"]) == episode for e in self.entries):
            return False
        entry = {"episode": episode, "eval_distance_mean": float(row["eval_distance_mean"]),
                 "file": f"ep{episode:06d}.pt"}
        ranked = sorted(self.entries + [entry], key=_rank)
        if entry not in ranked[:self.keep]:
            return False
        snapshot(self.folder / entry["file"])
        evicted = ranked[self.keep:]
        self.entries = ranked[:self.keep]
        self._write()
        for e in evicted:
            (self.folder / e["file"]).unlink(missing_ok=True)
        return True

    def _write(self) -> None:
        tmp = self.folder / f".{INDEX}.tmp"
        tmp.write_text(json.dumps({"candidates": sorted(self.entries, key=_rank)}, indent=1))
        os.replace(tmp, self.folder / INDEX)

    def revalidate(self, out: Path, score: Callable[[Path], dict[str, float]],
                   rule: str) -> dict[str, Any]:
        """Play every candidate (`score(path)` -> summarize()'s dict), copy the winner to
        best.pt and write best.json with every candidate's two figures."""
        if not self.entries:
            raise ValueError(f"{self.folder}: no candidate to re-validate")
        played = []
        for e in sorted(self.entries, key=_rank):
            stats = score(self.folder / e["file"])
            played.append({**e, "revalidation_distance_mean": stats["distance_mean"],
                           "revalidation_reward_mean": stats["reward_mean"]})
        winner = min(played, key=lambda p: (-p["revalidation_distance_mean"], p["episode"]))
        best = {"episode": winner["episode"],
                "eval_distance_mean": winner["eval_distance_mean"],
                "revalidation_distance_mean": winner["revalidation_distance_mean"],
                "revalidation_reward_mean": winner["revalidation_reward_mean"],
                "rule": rule, "candidates": played}
        write_best(out, self.folder / winner["file"], best)
        return best


def write_best(out: Path, source: Path, best: dict[str, Any]) -> None:
    """best.pt := a copy of `source` and best.json := `best` (why), each replaced whole, so a
    kill leaves the old pair's files or the new ones, never half a file."""
    tmp = out / ".best.pt.tmp"
    shutil.copyfile(source, tmp)
    os.replace(tmp, out / "best.pt")
    tmp_json = out / ".best.json.tmp"
    tmp_json.write_text(json.dumps(best, indent=2))
    os.replace(tmp_json, out / "best.json")


def play(checkpoint: Path, episodes: int, seed: int, env_name: str, profile: str,
         layout: Any) -> dict[str, float]:
    """A checkpoint's greedy policy on `episodes` worlds of `profile` (`layout`: the run's
    sensor layout object, as its training envs have it), one env per episode seeded from
    `seed` as the in-training validation and the test worker play them; summarized."""
    from navhd.learn.evaluate import evaluate
    from navhd.policy import Policy
    from navhd_bringup.cli.envs import make_vector_env

    policy = Policy.from_checkpoint(checkpoint)
    env = make_vector_env(episodes, seed, env=env_name, profile=profile, layout=layout)
    try:
        return evaluate(lambda obs: policy.act(obs)[0], env, episodes, seed,
                        history=policy.history)
    finally:
        env.close()
