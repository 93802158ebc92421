"""The units of work of an experiment's grid: one process each, each knowing its files.

A unit says whether its results on disk are complete for this pass (`needs_work()` is None),
what to run otherwise (`prepare()`: a fresh `navhd train`, a `--resume`, a test, a dataset), and
whether what ran finished it (`finish(rc)`). Nothing is kept in memory between passes: a rerun
after a kill reads the same files and carries on.
"""
from __future__ import annotations

import importlib.util
import json
import shlex
import shutil
from pathlib import Path
from typing import Any

import yaml

from navhd_bringup.experiments import schema
from navhd_bringup.experiments.runs import last_episode, read_json, read_rows, write_json
from navhd_bringup.experiments.spec import (
    DEFAULT_SENSORS,
    DQNStage,
    FirmwareBenchStage,
    ImitationStage,
    TestStage,
    run_id,
)

REPO = Path(__file__).resolve().parents[3]
BENCH_FIRMWARE = REPO / "bench" / "bench_firmware.py"
BENCH_RESULTS = REPO / "bench" / "results" / "firmware.json"
BOOK = "runner.json"


class RunConflict(RuntimeError):
    """Results on disk made with other settings than the spec's: never silently mixed."""


def display_path(path: Path) -> str:
    """Relative to the working directory where it can be (commands recorded in runs.csv must
    not carry this machine's absolute paths)."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def command_text(argv: list[str]) -> str:
    return shlex.join(["python", *argv])


def set_args(settings: dict[str, Any]) -> list[str]:
    """`--set key=value` as `navhd train` parses them back (JSON values are YAML)."""
    out: list[str] = []
    for key in sorted(settings):
        value = settings[key]
        out += ["--set", f"{key}={value if isinstance(value, str) else json.dumps(value)}"]
    return out


def sensors_args(sensors: int) -> list[str]:
    return [] if sensors == DEFAULT_SENSORS else ["--sensors", str(sensors)]


class Unit:
    """Base: the key, the dependencies, the bookkeeping file, progress in episodes."""

    kind = ""

    def __init__(self, experiment: str, stage: str, run: str, book: Path) -> None:
        self.experiment, self.stage, self.run = experiment, stage, run
        self.key = f"{experiment}/{stage}/{run}"
        self.book_path = book
        self.deps: list[Unit] = []
        self.episodes_total = 0
        self.log = book.with_suffix(".log")

    def book(self) -> dict[str, Any]:
        return read_json(self.book_path)

    def check(self) -> None:
        """Raise RunConflict if the files on disk belong to other settings."""

    def skip_reason(self) -> str | None:
        """Why this unit cannot run here at all (a module or a toolchain missing)."""
        return None

    def needs_work(self) -> str | None:
        raise NotImplementedError

    def command(self) -> list[str]:
        """argv after `python` (no side effect: the dry run prints it)."""
        raise NotImplementedError

    def prepare(self) -> list[str]:
        """Clear what a fresh start must not find, then the command; once the deps are done."""
        return self.command()

    def finish(self, rc: int) -> str | None:
        """None when the unit is complete, else what went wrong."""
        if rc != 0:
            return f"exit status {rc}"
        left = self.needs_work()
        return None if left is None else f"exited 0 but still needs to {left}"

    def episodes_done(self) -> int:
        return self.episodes_total if self.needs_work() is None else 0

    def status(self) -> str:
        """For runs.csv: done, partial, pending, failed or skipped."""
        if self.needs_work() is None:
            return "done"
        return str(self.book().get("status", "pending")) if self.book_path.exists() \
            else "pending"


class DqnUnit(Unit):
    """One `navhd train --algo dqn` run folder, trained up to `target` episodes this pass."""

    kind = "dqn"

    def __init__(self, experiment: str, stage: DQNStage, model: str, seed: int, sensors: int,
                 target: int, goal: int, results: Path) -> None:
        rid = run_id(model, sensors, seed, stage.recipe, stage.variant)
        self.dir = results / experiment / "runs" / rid
        super().__init__(experiment, stage.name, rid, self.dir / BOOK)
        self.log = self.dir / "train.log"
        self.spec_stage, self.model, self.seed, self.sensors = stage, model, seed, sensors
        self.target, self.goal = target, goal
        self.episodes_total = target
        self.metrics = self.dir / "metrics.csv"

    def expected_config(self) -> dict[str, Any]:
        from navhd.learn.dqn import DQNConfig
        from navhd_bringup.cli.train import split_overrides

        st = self.spec_stage
        trainer, hyper = split_overrides(st.settings_for(self.model), DQNConfig)
        expected = {"algo": "dqn", "model": self.model, "seed": self.seed,
                "sensors": None if self.sensors == DEFAULT_SENSORS else self.sensors,
                "profile": st.profile, "eval_every": st.eval_every,
                "eval_episodes": st.eval_episodes,
                "trainer": DQNConfig.from_dict({**self.recipe().trainer, **trainer}).to_dict(),
                "model_hyper": hyper}
        if st.recipe != "paper":  # runs from before recipes hold no key: they are the paper's
            expected["recipe"] = st.recipe
        return expected

    def recipe(self) -> Any:
        from navhd_bringup.recipes import get_recipe

        return get_recipe(self.spec_stage.recipe)

    def policy_checkpoint(self) -> Path:
        """What the run's tests play: best.pt where its recipe selects, else the last model.pt
        (schema.EPISODES: the rule is fixed before any test episode is seen)."""
        return self.dir / ("best.pt" if self.recipe().select_best else "model.pt")

    def config(self) -> dict[str, Any] | None:
        path = self.dir / "config.yaml"
        return yaml.safe_load(path.read_text()) if path.exists() else None

    def check(self) -> None:
        from navhd.learn.dqn import DQNConfig

        cfg = self.config()
        if cfg is None:
            return
        if isinstance(cfg.get("trainer"), dict):
            # A trainer setting added after the run was trained (n_step, say) is what the run
            # did at its default: a new setting's default must be the old behaviour, bit for
            # bit (src/test/test_nstep.py checks it for n_step). Settings unknown today still
            # differ.
            cfg = {**cfg, "trainer": {**DQNConfig().to_dict(), **cfg["trainer"]}}
        diff = [f"{k}: {cfg.get(k)!r} there, {v!r} in the spec"
                for k, v in self.expected_config().items() if cfg.get(k) != v]
        if diff:
            raise RunConflict(f"{display_path(self.dir)} was trained with other settings "
                              f"({'; '.join(diff)}); move it away or restore the spec")

    def needs_work(self) -> str | None:
        if not (self.dir / "model.pt").exists() or self.config() is None:
            return "train"
        last = last_episode(self.metrics)
        if last is not None and last >= self.target and self.book().get("finished") == last:
            return None
        cfg = self.config() or {}
        return "extend" if self.target > int(cfg.get("episodes", 0)) else "resume"

    def prepare(self) -> list[str]:
        if self.needs_work() == "train" and self.dir.exists():
            shutil.rmtree(self.dir)  # killed before its first checkpoint: nothing to keep
        return self.command()

    def command(self) -> list[str]:
        out = display_path(self.dir)
        if self.needs_work() == "train":
            st = self.spec_stage
            return ["-m", "navhd_bringup", "train", "--algo", "dqn", "--model", self.model,
                    "--seed", str(self.seed), *sensors_args(self.sensors),
                    "--episodes", str(self.target), "--eval-every", str(st.eval_every),
                    "--eval-episodes", str(st.eval_episodes), "--profile", st.profile,
                    *(["--recipe", st.recipe] if st.recipe != "paper" else []),
                    *set_args(st.settings_for(self.model)), "--out", out, "--no-progress"]
        return ["-m", "navhd_bringup", "train", "--resume", out, "--episodes",
                str(self.target), "--no-progress"]

    def finish(self, rc: int) -> str | None:
        last = last_episode(self.metrics)
        if rc == 0 and last is not None and last >= self.target:
            book = self.book()
            write_json(self.book_path, {**book, "finished": last})
        return super().finish(rc)

    def last(self) -> int | None:
        return last_episode(self.metrics)

    def episodes_done(self) -> int:
        return min(self.last() or 0, self.target)

    def status(self) -> str:
        last, book = self.last(), self.book()
        if last is None:
            return str(book.get("status", "pending"))
        if last >= self.goal and book.get("finished") == last:
            return "done"
        return "failed" if book.get("status") == "failed" else "partial"


class TestUnit(Unit):
    """A test stage's episodes of one dqn run's final policy (its last checkpoint)."""

    kind = "test"
    __test__ = False  # not a pytest class

    def __init__(self, experiment: str, stage: TestStage, source: DqnUnit, results: Path):
        self.out = results / experiment / "tests" / stage.name / f"{source.run}.csv"
        super().__init__(experiment, stage.name, source.run, self.out.with_suffix(".json"))
        self.spec_stage, self.source = stage, source
        self.deps = [source]
        self.episodes_total = stage.episodes
        self.eval_seed = schema.TEST_SEED_BASE + source.seed

    def skip_reason(self) -> str | None:
        if self.spec_stage.policy == "firmware" and \
                importlib.util.find_spec("navhd_bringup.experiments.hil") is None:
            return "navhd_bringup.experiments.hil (the firmware in the loop) is not there yet"
        return None

    def needs_work(self) -> str | None:
        rows = read_rows(self.out)
        trained = self.source.last()
        if len(rows) == self.spec_stage.episodes and trained is not None and \
                all(r["train_episodes"] == str(trained) for r in rows):
            return None
        return "test"

    def command(self) -> list[str]:
        src, st = self.source, self.spec_stage
        return ["-m", "navhd_bringup.experiments.worker", "test",
                "--checkpoint", display_path(src.policy_checkpoint()),
                "--experiment", self.experiment, "--run", src.run, "--model", src.model,
                "--seed", str(src.seed), "--sensors", str(src.sensors),
                "--train-episodes", str(src.last()), "--train-profile", src.spec_stage.profile,
                "--profile", st.profile, "--policy", st.policy, "--episodes", str(st.episodes),
                "--eval-seed", str(self.eval_seed), "--out", display_path(self.out)]


class DatasetUnit(Unit):
    """The user-play datasets of one imitation stage (navhd_bringup.experiments.userplay)."""

    kind = "dataset"

    def __init__(self, experiment: str, stage: ImitationStage, results: Path) -> None:
        self.dir = results / experiment / "data" / stage.name
        super().__init__(experiment, stage.name, "dataset", self.dir / BOOK)
        self.spec_stage = stage
        self.users: list[ImitationUnit] = []

    def skip_reason(self) -> str | None:
        if importlib.util.find_spec("navhd_bringup.experiments.userplay") is None:
            return "navhd_bringup.experiments.userplay (the user-play dataset) is not there yet"
        return None

    def index(self) -> dict[str, Any]:
        from navhd_bringup.experiments.worker import DATASET_INDEX

        return read_json(self.dir / DATASET_INDEX)

    def needs_work(self) -> str | None:
        if any(u.needs_work() is not None for u in self.users) or not self._index_matches():
            return "record"
        return None

    def _index_matches(self) -> bool:
        index, st = self.index(), self.spec_stage
        return (index.get("seed") == st.dataset_seed and index.get("minutes") == st.minutes
                and all(str(s) in index.get("files", {}) for s in st.sensors))

    def command(self) -> list[str]:
        st = self.spec_stage
        return ["-m", "navhd_bringup.experiments.worker", "dataset",
                "--out", display_path(self.dir), "--sensors", *map(str, st.sensors),
                "--seed", str(st.dataset_seed), "--minutes", str(st.minutes)]

    def finish(self, rc: int) -> str | None:
        if rc != 0:
            return f"exit status {rc}"
        return None if self._index_matches() else "wrote no complete dataset index"

    def file_for(self, sensors: int) -> tuple[Path, str]:
        entry = self.index()["files"][str(sensors)]
        return self.dir / entry["path"], entry["sha256"]


class ImitationUnit(Unit):
    """One `navhd train --algo imitation` run on the stage's dataset for its sensor count."""

    kind = "imitation"

    def __init__(self, experiment: str, stage: ImitationStage, model: str, seed: int,
                 sensors: int, dataset: DatasetUnit, results: Path) -> None:
        rid = run_id(model, sensors, seed)
        self.dir = results / experiment / "runs" / rid
        super().__init__(experiment, stage.name, rid, self.dir / BOOK)
        self.log = self.dir.with_name(f"{rid}.imitation.log")  # the folder is made afresh
        self.spec_stage, self.model, self.seed, self.sensors = stage, model, seed, sensors
        self.dataset = dataset
        self.deps = [dataset]
        dataset.users.append(self)

    def needs_work(self) -> str | None:
        if not (self.dir / "result.json").exists():
            return "train"
        index = self.dataset.index().get("files", {}).get(str(self.sensors))
        if index is not None and index.get("sha256") != self.book().get("dataset_sha256"):
            return "retrain"  # the dataset was regenerated with other settings
        return None

    def prepare(self) -> list[str]:
        if self.dir.exists():  # imitation runs do not resume: a short run starts over
            shutil.rmtree(self.dir)
        _, digest = self.dataset.file_for(self.sensors)
        self.dir.mkdir(parents=True)
        write_json(self.book_path, {"dataset_sha256": digest})
        return self.command()

    def command(self) -> list[str]:
        try:
            data = display_path(self.dataset.file_for(self.sensors)[0])
        except KeyError:  # the dry run, before the dataset exists
            data = f"{display_path(self.dataset.dir)}/<dataset for {self.sensors} sensors>"
        st = self.spec_stage
        return ["-m", "navhd_bringup", "train", "--algo", "imitation", "--model", self.model,
                "--seed", str(self.seed), *sensors_args(self.sensors),
                "--data", data, "--eval-episodes", str(st.eval_episodes),
                *set_args(st.overrides), "--out", display_path(self.dir), "--no-progress"]


class FirmwareBenchUnit(Unit):
    """bench/bench_firmware.py (builds the firmware, counts every model's instructions)."""

    kind = "firmware_bench"

    def __init__(self, experiment: str, stage: FirmwareBenchStage, results: Path) -> None:
        self.out = results / experiment / "firmware_bench.json"
        super().__init__(experiment, stage.name, "firmware",
                         self.out.with_name("firmware_bench.runner.json"))
        self.spec_stage = stage

    def skip_reason(self) -> str | None:
        if not BENCH_FIRMWARE.exists():
            return f"{BENCH_FIRMWARE} is not there (not a source checkout)"
        if shutil.which("arm-none-eabi-gcc") is None:
            return "no ARM toolchain (arm-none-eabi-gcc) on PATH"
        return None

    def needs_work(self) -> str | None:
        models = read_json(self.out).get("models", {})
        return None if all(m in models for m in self.spec_stage.models) else "bench"

    def command(self) -> list[str]:
        return [display_path(BENCH_FIRMWARE)]

    def finish(self, rc: int) -> str | None:
        if rc == 0 and BENCH_RESULTS.exists():
            write_json(self.out, read_json(BENCH_RESULTS))
        return super().finish(rc)
