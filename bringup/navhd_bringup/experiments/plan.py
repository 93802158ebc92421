"""A spec expanded into units: models x seeds x sensor counts per stage, tests per source run.

`expand` is pure (it reads no result file): the same spec and options give the same units in the
same order. A test stage on another experiment (`source: fig4a`) pulls in that experiment's dqn
units, shrunk the same way, so `navhd experiment fig4b` trains what it tests if it is missing.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from navhd_bringup.experiments.spec import (
    DQNStage,
    FirmwareBenchStage,
    ImitationStage,
    Spec,
    SpecError,
    TestStage,
    load_spec,
)
from navhd_bringup.experiments.units import (
    DatasetUnit,
    DqnUnit,
    FirmwareBenchUnit,
    ImitationUnit,
    TestUnit,
    Unit,
)


@dataclass(frozen=True)
class Pass:
    """What this invocation asks for on top of the specs."""

    results: Path
    smoke: bool = False
    seeds: int | None = None
    episodes: int | None = None

    def spec_for_pass(self, spec: Spec) -> Spec:
        return spec.shrink(smoke=self.smoke, seeds=self.seeds, episodes=self.episodes)

    def spec_goal(self, spec: Spec) -> Spec:
        """The spec's own targets (only --smoke changes them; --seeds/--episodes are a pass)."""
        return spec.shrink(smoke=self.smoke)


@dataclass
class Plan:
    specs: dict[str, Spec] = field(default_factory=dict)
    units: dict[str, Unit] = field(default_factory=dict)
    owned: dict[str, list[Unit]] = field(default_factory=dict)
    """experiment -> the units whose rows go into its CSVs."""

    def add(self, unit: Unit) -> Unit:
        """The unit already planned under this key, or this one."""
        return self.units.setdefault(unit.key, unit)


def load_with_sources(names: list[str]) -> dict[str, Spec]:
    """The named specs and, recursively, every spec their test stages read."""
    specs: dict[str, Spec] = {}
    todo = list(names)
    while todo:
        name = todo.pop(0)
        spec = load_spec(name)
        if spec.name in specs:
            continue
        specs[spec.name] = spec
        for st in spec.stages_of(TestStage):
            if st.source != spec.name and st.source not in specs:
                todo.append(st.source)
    return specs


def expand(specs: dict[str, Spec], wanted: list[str], opts: Pass, goal: bool = False) -> Plan:
    """Units of the `wanted` experiments (and the source runs their tests need).

    goal=True expands the specs' own targets instead of this pass's (for runs.csv's status)."""
    plan = Plan(specs=specs)
    for name in wanted:
        _expand_one(plan, name, opts, goal, owner=True)
    return plan


def _expand_one(plan: Plan, name: str, opts: Pass, goal: bool, owner: bool) -> list[DqnUnit]:
    spec = plan.specs[name]
    this = opts.spec_goal(spec) if goal else opts.spec_for_pass(spec)
    full = opts.spec_goal(spec)
    owned = plan.owned.setdefault(name, []) if owner else []
    dqn_units: list[DqnUnit] = []
    for st, full_st in zip(this.stages, full.stages, strict=True):
        if isinstance(st, DQNStage):
            assert isinstance(full_st, DQNStage)
            for model in st.models:
                for sensors in st.sensors:
                    for seed in st.seeds:
                        unit = plan.add(DqnUnit(name, st, model, seed, sensors, st.episodes,
                                                full_st.episodes, opts.results))
                        assert isinstance(unit, DqnUnit)
                        dqn_units.append(unit)
                        owned.append(unit)
        elif isinstance(st, ImitationStage):
            dataset = plan.add(DatasetUnit(name, st, opts.results))
            assert isinstance(dataset, DatasetUnit)
            owned.append(dataset)
            for model in st.models:
                for sensors in st.sensors:
                    for seed in st.seeds:
                        owned.append(plan.add(ImitationUnit(name, st, model, seed, sensors,
                                                            dataset, opts.results)))
        elif isinstance(st, FirmwareBenchStage):
            owned.append(plan.add(FirmwareBenchUnit(name, st, opts.results)))
    for st in this.stages:
        if not isinstance(st, TestStage):
            continue
        sources = (dqn_units if st.source == name
                   else _expand_one(plan, st.source, opts, goal, owner=False))
        chosen = [u for u in sources if (st.models is None or u.model in st.models)
                  and (st.recipes is None or u.spec_stage.recipe in st.recipes)]
        if not chosen:
            raise SpecError(f"{name}: test stage {st.name!r} finds no dqn run of "
                            f"{st.source!r} for models {st.models}")
        for src in chosen:
            owned.append(plan.add(TestUnit(name, st, src, opts.results)))
    return dqn_units
