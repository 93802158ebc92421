"""An experiment as a declarative spec: bringup/config/experiments/NAME.yaml.

A spec names the experiment, the paper's figure it reproduces, and its stages:

- `dqn`: Double DQN runs, one per model x seed x sensor count (`navhd train --algo dqn`);
- `imitation`: imitation runs on the user-play dataset, models x seeds x sensor counts;
- `test`: the final policies of the dqn runs of this experiment or another (`source`), tested for
  `episodes` episodes in a profile, with the float model or the firmware in the loop, or the
  full-state oracle (`policy: oracle`, navhd_sim.oracle) in the same episodes as the ceiling;
- `firmware_bench`: bench/bench_firmware.py's Table IV figures.

`load_spec` validates everything it can before anything runs (unknown keys, unknown models,
bad counts, hyperparameter typos, clashing run ids), so a typo fails in a second, not after an
hour of training. `Spec.shrink` gives the reduced passes: `--smoke`, `--seeds K`, `--episodes N`.
"""
from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

SPECS_DIR = Path(__file__).resolve().parents[2] / "config" / "experiments"
"""Where `navhd experiment NAME` looks for NAME.yaml."""

DEFAULT_SENSORS = 8
"""The micro:bot's own eight sonars (navhd.layout.default_layout); other counts are rings."""

POLICIES = ("float", "firmware", "oracle")
FIRMWARE_MODELS = ("navhd",)
"""Only NavHD runs in the app firmware (DNN and ReactHD exist only as bench images)."""

# Smoke size: a few episodes, one seed, tiny evaluations; enough to run every code path.
SMOKE_EPISODES = 6
SMOKE_EVAL_EVERY = 3
SMOKE_EVAL_EPISODES = 2
SMOKE_TEST_EPISODES = 2
SMOKE_MINUTES = 0.25
SMOKE_DQN_SET = {"learning_starts": 64}  # so a few updates happen inside 6 episodes
SMOKE_IMITATION_SET = {"max_epochs": 3}


def run_id(model: str, sensors: int, seed: int, recipe: str = "paper", variant: str = "") -> str:
    """"navhd-s0" for the robot's 8 sonars, "navhd-d108-s0" for a ring of 108; a recipe other
    than the paper's is named too: "navhd-robust-s0", and a stage's variant after it (one
    recipe with other `set` values in one experiment): "navhd-robust-adv44-s0"."""
    name = model if recipe == "paper" else f"{model}-{recipe}"
    if variant:
        name += f"-{variant}"
    if sensors == DEFAULT_SENSORS:
        return f"{name}-s{seed}"
    return f"{name}-d{sensors}-s{seed}"


class SpecError(ValueError):
    """A spec that cannot run; the message names the file and the offending key."""


@dataclass(frozen=True)
class DQNStage:
    name: str
    models: tuple[str, ...]
    seeds: tuple[int, ...]
    sensors: tuple[int, ...]
    episodes: int
    eval_every: int
    eval_episodes: int
    profile: str
    overrides: dict[str, Any]
    model_overrides: dict[str, dict[str, Any]]
    kind: str = "dqn"
    recipe: str = "paper"
    """`navhd train --recipe` (navhd_bringup.recipes); its runs' ids name it unless paper."""
    variant: str = ""
    """Named in its runs' ids after the recipe, so that stages of one recipe that differ in
    `set` (tau 40, 44, 48) live in one experiment and its report tells them apart."""

    def settings_for(self, model: str) -> dict[str, Any]:
        """`--set` values for one model: the stage's, then the model's own on top."""
        return {**self.overrides, **self.model_overrides.get(model, {})}


@dataclass(frozen=True)
class ImitationStage:
    name: str
    models: tuple[str, ...]
    seeds: tuple[int, ...]
    sensors: tuple[int, ...]
    minutes: float
    dataset_seed: int
    eval_episodes: int
    overrides: dict[str, Any]
    kind: str = "imitation"


@dataclass(frozen=True)
class TestStage:
    name: str
    source: str
    models: tuple[str, ...] | None
    episodes: int
    profile: str
    policy: str
    kind: str = "test"
    recipes: tuple[str, ...] | None = None
    """Only the source's dqn runs of these recipes (None: all); an oracle stage names one, as
    its episodes are the same for every run of a training seed."""
    __test__ = False  # not a pytest class


@dataclass(frozen=True)
class FirmwareBenchStage:
    name: str
    models: tuple[str, ...]
    kind: str = "firmware_bench"


Stage = DQNStage | ImitationStage | TestStage | FirmwareBenchStage


@dataclass(frozen=True)
class Spec:
    name: str
    title: str
    figure: str
    stages: tuple[Stage, ...]
    path: Path | None = field(default=None, compare=False)

    def stages_of(self, kind: type) -> list[Any]:
        return [s for s in self.stages if isinstance(s, kind)]

    def shrink(self, *, smoke: bool = False, seeds: int | None = None,
               episodes: int | None = None) -> Spec:
        """This spec for a reduced pass: `smoke` (tiny everything), the first `seeds` seeds,
        and dqn runs capped at `episodes` (a later pass without the cap extends them)."""
        stages: list[Stage] = []
        for st in self.stages:
            if isinstance(st, DQNStage):
                st = _shrink_dqn(st, smoke, seeds, episodes)
            elif isinstance(st, ImitationStage):
                st = _shrink_imitation(st, smoke, seeds)
            elif isinstance(st, TestStage) and smoke:
                st = dataclasses.replace(st, episodes=min(st.episodes, SMOKE_TEST_EPISODES))
            stages.append(st)
        return dataclasses.replace(self, stages=tuple(stages))


def _first(seeds: tuple[int, ...], k: int | None) -> tuple[int, ...]:
    return seeds if k is None else seeds[:k]


def _shrink_dqn(st: DQNStage, smoke: bool, seeds: int | None, episodes: int | None) -> DQNStage:
    if smoke:
        st = dataclasses.replace(
            st, seeds=st.seeds[:1], episodes=min(st.episodes, SMOKE_EPISODES),
            eval_every=min(st.eval_every, SMOKE_EVAL_EVERY),
            eval_episodes=min(st.eval_episodes, SMOKE_EVAL_EPISODES),
            overrides={**st.overrides, **SMOKE_DQN_SET})
    if episodes is not None:
        st = dataclasses.replace(st, episodes=min(st.episodes, episodes))
    return dataclasses.replace(st, seeds=_first(st.seeds, seeds))


def _shrink_imitation(st: ImitationStage, smoke: bool, seeds: int | None) -> ImitationStage:
    if smoke:
        # the smallest and the largest sensor count keep both ends of Fig. 5a's axis
        ends = tuple(dict.fromkeys((st.sensors[0], st.sensors[-1])))
        st = dataclasses.replace(
            st, seeds=st.seeds[:1], sensors=ends, minutes=min(st.minutes, SMOKE_MINUTES),
            eval_episodes=min(st.eval_episodes, SMOKE_EVAL_EPISODES),
            overrides={**st.overrides, **SMOKE_IMITATION_SET})
    return dataclasses.replace(st, seeds=_first(st.seeds, seeds))


def spec_path(name_or_path: str | Path) -> Path:
    """NAME (a spec in SPECS_DIR) or a path to a YAML file."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml"):
        return p
    return SPECS_DIR / f"{name_or_path}.yaml"


def available_specs() -> list[str]:
    return sorted(p.stem for p in SPECS_DIR.glob("*.yaml"))


def load_spec(name_or_path: str | Path) -> Spec:
    path = spec_path(name_or_path)
    if not path.exists():
        raise SpecError(f"no experiment {str(name_or_path)!r} ({path} does not exist); "
                        f"known: {', '.join(available_specs())}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise SpecError(f"{path.name}: not valid YAML: {exc}") from None
    return parse_spec(raw, where=path.name, path=path)


_TOP_KEYS = {"name": True, "title": True, "figure": True, "stages": True, "comment": False}
_STAGE_KEYS: dict[str, dict[str, bool]] = {  # key -> required
    "dqn": {"kind": True, "name": False, "models": True, "seeds": True, "sensors": False,
            "episodes": True, "eval_every": True, "eval_episodes": True, "profile": False,
            "set": False, "model_set": False, "recipe": False,
            "variant": False},
    "imitation": {"kind": True, "name": False, "models": True, "seeds": True, "sensors": True,
                  "minutes": False, "dataset_seed": False, "eval_episodes": False, "set": False},
    "test": {"kind": True, "name": False, "source": False, "models": False, "episodes": True,
             "profile": True, "policy": True, "recipes": False},
    "firmware_bench": {"kind": True, "name": False, "models": False},
}


def parse_spec(raw: Any, where: str = "spec", path: Path | None = None) -> Spec:
    """A validated Spec from the YAML's data; `where` prefixes every error message."""
    top = _mapping(raw, where)
    _check_keys(top, _TOP_KEYS, where)
    name = _text(top["name"], f"{where}: name")
    if path is not None and path.parent == SPECS_DIR and name != path.stem:
        raise SpecError(f"{where}: name {name!r} differs from the file's name {path.stem!r}")
    stages_raw = top["stages"]
    if not isinstance(stages_raw, list) or not stages_raw:
        raise SpecError(f"{where}: stages must be a non-empty list")
    stages = [_parse_stage(s, name, f"{where}: stages[{i}]") for i, s in enumerate(stages_raw)]
    spec = Spec(name=name, title=_text(top["title"], f"{where}: title"),
                figure=_text(top["figure"], f"{where}: figure"), stages=tuple(stages), path=path)
    _check_unique(spec, where)
    return spec


def _parse_stage(raw: Any, experiment: str, where: str) -> Stage:
    st = _mapping(raw, where)
    kind = st.get("kind")
    if kind not in _STAGE_KEYS:
        raise SpecError(f"{where}: kind must be one of {sorted(_STAGE_KEYS)}, got {kind!r}")
    _check_keys(st, _STAGE_KEYS[kind], where)
    name = _text(st.get("name", kind), f"{where}: name")
    if kind == "dqn":
        models = _models(st["models"], f"{where}: models", rl_only=True)
        overrides = _settings(st.get("set", {}), f"{where}: set")
        model_set_raw = _mapping(st.get("model_set", {}), f"{where}: model_set")
        model_overrides = {}
        for model, values in model_set_raw.items():
            if model not in models:
                raise SpecError(f"{where}: model_set names {model!r}, not in models {models}")
            model_overrides[model] = _settings(values, f"{where}: model_set.{model}")
        recipe = _recipe(st.get("recipe", "paper"), f"{where}: recipe")
        stage = DQNStage(
            name=name, models=models, seeds=_seeds(st["seeds"], f"{where}: seeds"),
            sensors=_sensors(st.get("sensors", [DEFAULT_SENSORS]), f"{where}: sensors"),
            episodes=_count(st["episodes"], f"{where}: episodes"),
            eval_every=_count(st["eval_every"], f"{where}: eval_every"),
            eval_episodes=_count(st["eval_episodes"], f"{where}: eval_episodes"),
            profile=_profile(st.get("profile", recipe.profile), f"{where}: profile"),
            overrides=overrides, model_overrides=model_overrides, recipe=recipe.name,
            variant=_variant(st.get("variant", ""), recipe.name, f"{where}: variant"))
        for model in models:
            _check_dqn_settings(model, stage.settings_for(model), f"{where}: set ({model})")
        return stage
    if kind == "imitation":
        overrides = _settings(st.get("set", {}), f"{where}: set")
        models = _models(st["models"], f"{where}: models", rl_only=False)
        if "navhd-perm" in models:
            raise SpecError(f"{where}: navhd-perm stacks whole episodes' frames; it cannot "
                            "learn from the user-play pairs (train it by DQN)")
        for model in models:
            _check_imitation_settings(model, overrides, f"{where}: set ({model})")
        minutes = st.get("minutes", 6.0)
        if isinstance(minutes, bool) or not isinstance(minutes, int | float) or minutes <= 0:
            raise SpecError(f"{where}: minutes must be a positive number, got {minutes!r}")
        return ImitationStage(
            name=name, models=models, seeds=_seeds(st["seeds"], f"{where}: seeds"),
            sensors=_sensors(st["sensors"], f"{where}: sensors"), minutes=float(minutes),
            dataset_seed=_count(st.get("dataset_seed", 0), f"{where}: dataset_seed", low=0),
            eval_episodes=_count(st.get("eval_episodes", 10), f"{where}: eval_episodes"),
            overrides=overrides)
    if kind == "test":
        policy = st["policy"]
        if policy not in POLICIES:
            raise SpecError(f"{where}: policy must be one of {list(POLICIES)}, got {policy!r}")
        models = (None if st.get("models") is None
                  else _models(st["models"], f"{where}: models", rl_only=True))
        if policy == "firmware":
            if models is None or any(m not in FIRMWARE_MODELS for m in models):
                raise SpecError(f"{where}: policy firmware runs only {list(FIRMWARE_MODELS)} "
                                "(the app firmware's model); list them under models")
        recipes = None
        if st.get("recipes") is not None:
            if not isinstance(st["recipes"], list) or not st["recipes"]:
                raise SpecError(f"{where}: recipes must be a non-empty list of recipe names")
            recipes = tuple(_recipe(r, f"{where}: recipes").name for r in st["recipes"])
        return TestStage(name=name, source=_text(st.get("source", experiment),
                                                 f"{where}: source"),
                         models=models, episodes=_count(st["episodes"], f"{where}: episodes"),
                         profile=_profile(st["profile"], f"{where}: profile"), policy=policy,
                         recipes=recipes)
    models = _models(st.get("models", ["navhd", "dnn", "reacthd"]), f"{where}: models",
                     rl_only=False)
    bench_models = ("navhd", "dnn", "reacthd")
    if any(m not in bench_models for m in models):
        raise SpecError(f"{where}: bench/bench_firmware.py measures only {list(bench_models)}")
    return FirmwareBenchStage(name=name, models=models)


def _check_unique(spec: Spec, where: str) -> None:
    names = [s.name for s in spec.stages]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise SpecError(f"{where}: stage names must be unique, repeated: {dup} (set name:)")
    tests = [(s.source, s.profile, s.policy) for s in spec.stages if isinstance(s, TestStage)]
    if len({t[1:] for t in tests}) != len(tests):
        raise SpecError(f"{where}: two test stages with the same profile and policy; "
                        "their episodes.csv rows could not be told apart")
    seen: dict[str, str] = {}
    for st in spec.stages:
        if not isinstance(st, DQNStage | ImitationStage):
            continue
        for model in st.models:
            for sensors in st.sensors:
                for seed in st.seeds:
                    rid = (run_id(model, sensors, seed, st.recipe, st.variant)
                           if isinstance(st, DQNStage) else run_id(model, sensors, seed))
                    if rid in seen:
                        raise SpecError(f"{where}: run {rid} appears in stages {seen[rid]!r} "
                                        f"and {st.name!r}; one experiment holds each run once")
                    seen[rid] = st.name


def _check_keys(raw: dict, keys: dict[str, bool], where: str) -> None:
    unknown = sorted(set(raw) - set(keys))
    if unknown:
        raise SpecError(f"{where}: unknown keys {unknown}; known: {sorted(keys)}")
    missing = sorted(k for k, required in keys.items() if required and k not in raw)
    if missing:
        raise SpecError(f"{where}: missing keys {missing}")


def _mapping(raw: Any, where: str) -> dict:
    if not isinstance(raw, dict):
        raise SpecError(f"{where}: must be a mapping, got {type(raw).__name__}")
    return raw


def _text(raw: Any, where: str) -> str:
    if not isinstance(raw, str) or not raw.strip():
        raise SpecError(f"{where}: must be a non-empty string, got {raw!r}")
    return raw


def _count(raw: Any, where: str, low: int = 1) -> int:
    if isinstance(raw, bool) or not isinstance(raw, int) or raw < low:
        raise SpecError(f"{where}: must be an integer >= {low}, got {raw!r}")
    return raw


def _int_list(raw: Any, where: str, low: int, high: int | None = None) -> tuple[int, ...]:
    if not isinstance(raw, list) or not raw:
        raise SpecError(f"{where}: must be a non-empty list of integers, got {raw!r}")
    values = tuple(_count(v, where, low) for v in raw)
    if high is not None and any(v > high for v in values):
        raise SpecError(f"{where}: at most {high}, got {list(values)}")
    if len(set(values)) != len(values):
        raise SpecError(f"{where}: repeated values in {list(values)}")
    return values


def _seeds(raw: Any, where: str) -> tuple[int, ...]:
    return _int_list(raw, where, low=0)


def _sensors(raw: Any, where: str) -> tuple[int, ...]:
    from navhd.layout import MAX_SENSORS

    return _int_list(raw, where, low=1, high=MAX_SENSORS)


def _models(raw: Any, where: str, rl_only: bool) -> tuple[str, ...]:
    from navhd.models import MODELS, rl_models

    if not isinstance(raw, list) or not raw:
        raise SpecError(f"{where}: must be a non-empty list of model names, got {raw!r}")
    known = rl_models() if rl_only else sorted(MODELS)
    for m in raw:
        if m not in known:
            what = "Q-learning model" if rl_only and m in MODELS else "model"
            raise SpecError(f"{where}: unknown {what} {m!r}; known: {', '.join(known)}")
    if len(set(raw)) != len(raw):
        raise SpecError(f"{where}: repeated models in {raw}")
    return tuple(raw)


def _recipe(raw: Any, where: str) -> Any:
    from navhd_bringup.recipes import RECIPES

    if raw not in RECIPES:
        raise SpecError(f"{where}: unknown recipe {raw!r}; known: {sorted(RECIPES)}")
    return RECIPES[raw]


def _variant(raw: Any, recipe: str, where: str) -> str:
    """A short lower-case name; never one a run id's own parts could be read as (a seed "s3", a
    sensor count "d108") nor one that, after its recipe, spells another recipe."""
    from navhd_bringup.recipes import RECIPES

    if raw == "":
        return ""
    if not isinstance(raw, str) or not re.fullmatch(r"[a-z][a-z0-9]{0,15}", raw) \
            or re.fullmatch(r"[sd][0-9]+", raw):
        raise SpecError(f"{where}: must be 1-16 lower-case letters and digits starting with a "
                        f"letter, not s<N> or d<N> (run ids use those), got {raw!r}")
    if f"{recipe}-{raw}" in RECIPES or (recipe == "paper" and raw in RECIPES):
        raise SpecError(f"{where}: {raw!r} after recipe {recipe!r} reads as another recipe")
    return raw


def _profile(raw: Any, where: str) -> str:
    from navhd_sim.profiles import PROFILES

    if raw not in PROFILES:
        raise SpecError(f"{where}: unknown profile {raw!r}; known: {sorted(PROFILES)}")
    return str(raw)


def _settings(raw: Any, where: str) -> dict[str, Any]:
    values = _mapping(raw, where)
    for key, value in values.items():
        if not isinstance(key, str) or not key:
            raise SpecError(f"{where}: keys must be names, got {key!r}")
        if isinstance(value, dict):
            raise SpecError(f"{where}.{key}: must be a value (number, string, list), not a map")
    return dict(values)


def _check_dqn_settings(model: str, settings: dict[str, Any], where: str) -> None:
    from navhd.learn.dqn import DQNConfig

    _check_settings(model, settings, DQNConfig, where)


def _check_imitation_settings(model: str, settings: dict[str, Any], where: str) -> None:
    from navhd.learn.imitation import ImitationConfig

    _check_settings(model, settings, ImitationConfig, where)


def _check_settings(model: str, settings: dict[str, Any], trainer_cls: type, where: str) -> None:
    """The split `navhd train --set` makes: trainer keys to the trainer, the rest to the model;
    both are tried here so a typo fails at load time, not in the middle of a grid."""
    from navhd.models import build
    from navhd_bringup.cli.train import split_overrides

    trainer, hyper = split_overrides(settings, trainer_cls)
    try:
        trainer_cls.from_dict(trainer)
        build(model, **{"d": DEFAULT_SENSORS, "k": 4, **hyper})
    except (KeyError, TypeError, ValueError) as exc:
        raise SpecError(f"{where}: {exc}") from None
