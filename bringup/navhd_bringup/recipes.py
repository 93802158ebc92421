"""Training recipes for `navhd train --recipe NAME` (docs/ROBUST.md).

- `paper` (the default): the paper's settings, exactly what `navhd train` did before recipes:
  Table III's hyperparameters (DQNConfig's defaults), trained and validated in `--profile`
  (default nominal), the last checkpoint is the run's policy.
- `robust`: domain randomization (profile `randomized`, navhd_sim.randomize), validation on
  randomized worlds of the validation seeds (seed + 10_000: never a training or a test seed,
  never a held-out profile), and evaluation-based checkpoint selection: `best.pt` beside
  `model.pt`, by SELECTION_RULE, declared here before any run.
- `robust-select`, `robust-mix`: robust's validation and selection over the paper's nominal
  training, or over training worlds half nominal and half randomized (`randomized-mix`).
- `robust-rv`: robust's training, bit for bit, with best.pt re-validated: of its 5 best
  evaluations, the best on 100 fresh validation worlds (navhd_bringup.revalidate).

A recipe sets defaults: `--profile` and `--set` on the command line still win (and the run's
config.yaml records the recipe, its settings and what was overridden).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

SELECTION_RULE = ("best.pt = the evaluation with the highest eval_distance_mean on the "
                  "validation worlds (ties: the earlier one), episode 0 included")
"""The pre-declared checkpoint selection rule of recipes with select_best."""


@dataclass(frozen=True)
class Recipe:
    name: str
    profile: str
    """Training profile unless --profile is given."""
    eval_profile: str | None
    """Validation profile (in-training evaluations, best.pt); None = the training profile."""
    trainer: dict[str, Any] = field(default_factory=dict)
    """DQNConfig settings on top of the defaults (under --set)."""
    select_best: bool = False
    """Keep best.pt by SELECTION_RULE."""
    doc: str = ""
    revalidate_top: int = 0
    """With select_best: best.pt from re-validating this many best evaluations (0: off)."""
    revalidate_episodes: int = 0
    """How many fresh validation worlds each of them plays."""

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        if self.select_best:
            out["selection_rule"] = SELECTION_RULE
        if self.revalidate_top:
            from navhd_bringup.revalidate import revalidation_rule

            out["selection_rule"] = revalidation_rule(self.revalidate_top,
                                                      self.revalidate_episodes)
        else:  # the recipes from before re-validation record exactly what they did then
            del out["revalidate_top"], out["revalidate_episodes"]
        return out


RECIPES: dict[str, Recipe] = {
    "paper": Recipe(
        name="paper", profile="nominal", eval_profile=None,
        doc="the paper's Table III settings in the nominal world; the last checkpoint"),
    "robust": Recipe(
        name="robust", profile="randomized", eval_profile="randomized", select_best=True,
        doc="domain randomization, validation on randomized worlds of validation seeds, "
            "best.pt by the pre-declared rule"),
    # Variants of `robust`, measured against it (docs/ROBUST.md, "Variants of the robust
    # recipe"): its policies stop improving after ~1,000 episodes in randomized worlds, where
    # the paper's keep climbing in nominal. Each keeps robust's validation and selection.
    "robust-select": Recipe(
        name="robust-select", profile="nominal", eval_profile="randomized", select_best=True,
        doc="the paper's training in the nominal world, validation on randomized worlds of "
            "validation seeds, best.pt by the pre-declared rule"),
    "robust-mix": Recipe(
        name="robust-mix", profile="randomized-mix", eval_profile="randomized",
        select_best=True,
        doc="half the training episodes nominal, half randomized; validation and best.pt "
            "as robust"),
    # Issue 16, docs/EARLY_TERMINATION.md round 6: the 20-episode validation's noise is about
    # the size of a run's checkpoint-to-checkpoint differences near its peak.
    "robust-rv": Recipe(
        name="robust-rv", profile="randomized", eval_profile="randomized", select_best=True,
        revalidate_top=5, revalidate_episodes=100,
        doc="robust's training and validation; best.pt = of the 5 best evaluations, the best "
            "on 100 fresh randomized validation worlds"),
}


def get_recipe(name: str) -> Recipe:
    if name not in RECIPES:
        raise ValueError(f"unknown recipe {name!r}; known: {sorted(RECIPES)}")
    return RECIPES[name]
