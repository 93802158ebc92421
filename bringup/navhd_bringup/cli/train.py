"""`navhd train`: imitation or Double DQN, with metrics, checkpoints and resume.

Writes into --out: config.yaml (every setting and the seed), metrics.csv (one row per
evaluation), model.pt (checkpoint, rewritten atomically at every evaluation), tb/ (TensorBoard);
with a recipe that selects (`--recipe robust`, navhd_bringup.recipes), best.pt and best.json (the
checkpoint the pre-declared rule picks, and why); with one that re-validates (`--recipe
robust-rv`), candidates/ too: slim snapshots of the best evaluations (navhd_bringup.revalidate).
`navhd train --resume DIR` continues a DQN run from its last checkpoint (e.g. after kill -9):
metrics rows written after that checkpoint are dropped and the run goes on appending.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from navhd.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from navhd.learn.dqn import DQNConfig, DQNTrainer, train_loop
from navhd.learn.evaluate import evaluate
from navhd.learn.imitation import ImitationConfig, ImitationTrainer
from navhd.models import build, trainable_models
from navhd_bringup.cli.envs import SIM, make_demonstrator, make_vector_env, sim_layout
from navhd_bringup.recipes import RECIPES, SELECTION_RULE, get_recipe

DEFAULT_EPISODES = 1000
DQN_COLUMNS = ["episode", "env_steps", "updates", "wall_s", "eval_reward_mean", "eval_reward_std",
               "eval_distance_mean", "eval_distance_std", "eval_collisions", "epsilon"]
IMITATION_COLUMNS = ["epoch", "wall_s", "train_loss", "val_loss", "val_acc", "train_acc",
                     "test_acc", "episode", "env_steps", "eval_reward_mean", "eval_reward_std",
                     "eval_distance_mean", "epsilon"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algo", choices=["dqn", "imitation"], default="dqn")
    parser.add_argument("--model", choices=trainable_models(), default="navhd")
    # None = not given: `--resume DIR --episodes N` must tell "N" from the default, N = 1000 too
    parser.add_argument("--episodes", type=int, default=None,
                        help=f"DQN: training episodes; imitation: demonstrator episodes to record "
                             f"when no --data is given (default {DEFAULT_EPISODES}; with "
                             f"--resume: the run's own)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, help="run folder (required unless --resume)")
    parser.add_argument("--sensors", type=int, default=None,
                        help="number of sensors on a ring (default: the 8-sensor layout)")
    parser.add_argument("--data", nargs="+", default=[], metavar="PATH",
                        help=".npz files or rosbag2 recordings (imitation pairs, or DQN "
                             "transitions that pre-fill the replay buffer)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE",
                        help="override a hyperparameter (trainer or model), e.g. lr=3e-4, n=512")
    parser.add_argument("--resume", type=Path, metavar="DIR", help="continue the run in DIR")
    parser.add_argument("--recipe", choices=sorted(RECIPES), default="paper",
                        help="DQN settings as a set (navhd_bringup.recipes, docs/ROBUST.md): "
                             "paper (default, Table III in nominal) or robust (domain "
                             "randomization, validation worlds, best.pt)")
    parser.add_argument("--profile", default=None,
                        help="simulator profile (default: the recipe's; nominal for paper)")
    parser.add_argument("--eval-every", type=int, default=100, metavar="E",
                        help="evaluate every E training episodes")
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--env", default=SIM,
                        help="'navhd_sim' or 'package.module:function' returning a vector env")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def parse_overrides(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"navhd train: --set wants KEY=VALUE, got {item!r}")
        out[key.strip()] = _parse_value(value)
    return out


def _parse_value(text: str) -> Any:
    """int, then float (YAML 1.1 would read "3e-3" as a string), then any YAML value."""
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return yaml.safe_load(text)


def split_overrides(overrides: dict[str, Any], trainer_cls: type) -> tuple[dict, dict]:
    """(trainer settings, model hyperparameters): a key the trainer knows goes to the trainer."""
    trainer_keys = set(trainer_cls.__dataclass_fields__)
    trainer = {k: v for k, v in overrides.items() if k in trainer_keys}
    model = {k: v for k, v in overrides.items() if k not in trainer_keys}
    return trainer, model


class MetricsCSV:
    """Appends rows to metrics.csv, flushed and fsynced so a kill loses at most the current row."""

    def __init__(self, path: Path, columns: list[str], keep_until_episode: int | None = None):
        self.path, self.columns = path, columns
        if keep_until_episode is not None and path.exists():
            with path.open(newline="") as f:
                rows = [r for r in csv.DictReader(f)
                        if r.get("episode") not in (None, "") and
                        int(r["episode"]) <= keep_until_episode]
            self._rewrite(rows)
        elif not path.exists() or keep_until_episode is None:
            self._rewrite([])

    def _rewrite(self, rows: list[dict]) -> None:
        tmp = self.path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, self.columns)
            writer.writeheader()
            writer.writerows(rows)
        tmp.replace(self.path)

    def evaluation_at(self, episode: int) -> dict[str, Any] | None:
        """The evaluation row written at `episode` (episode, distance and reward as numbers)."""
        with self.path.open(newline="") as f:
            for r in csv.DictReader(f):
                if r.get("episode") not in (None, "") and int(r["episode"]) == episode:
                    return {"episode": episode,
                            "eval_distance_mean": float(r["eval_distance_mean"]),
                            "eval_reward_mean": float(r["eval_reward_mean"])}
        return None

    def append(self, row: dict[str, Any]) -> None:
        import os  # here, not at the top: this method is the file's only user

        # One row per epoch or evaluation; fsync costs ~3 ms a row here (ext4), nothing beside
        # an epoch or the checkpoint written after each evaluation.
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, self.columns, extrasaction="ignore").writerow(row)
            f.flush()
            os.fsync(f.fileno())


def _seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed)


def _layout_for(cfg: dict[str, Any]) -> Any:
    if cfg["env"] != SIM or cfg["sensors"] is None:
        return None
    from navhd_bringup.cli.envs import sim_layout

    return sim_layout(cfg["sensors"])


def _tb_writer(out: Path, purge_step: int | None = None):
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(str(out / "tb"), purge_step=purge_step)


def run(args: argparse.Namespace) -> int:
    torch.set_num_threads(1)  # small models: threads cost more than they give
    try:
        if args.resume is not None:
            return _resume(args)
        if args.out is None:
            print("navhd train: --out DIR is required (or --resume DIR)", file=sys.stderr)
            return 2
        overrides = parse_overrides(args.overrides)
        trainer_cls = DQNConfig if args.algo == "dqn" else ImitationConfig
        trainer_settings, model_hyper = split_overrides(overrides, trainer_cls)
        recipe = get_recipe(args.recipe)
        if args.algo != "dqn" and args.recipe != "paper":
            raise ValueError(f"--recipe {args.recipe} is a DQN recipe")
        if args.algo == "dqn":
            trainer_settings = {**recipe.trainer, **trainer_settings}  # --set wins
        trainer_cfg = trainer_cls.from_dict(trainer_settings)
        profile = recipe.profile if args.profile is None else args.profile
        cfg = {
            "algo": args.algo, "model": args.model,
            "episodes": DEFAULT_EPISODES if args.episodes is None else args.episodes,
            "seed": args.seed,
            "sensors": args.sensors, "profile": profile, "env": args.env,
            "eval_every": args.eval_every, "eval_episodes": args.eval_episodes,
            "data": [str(p) for p in args.data], "trainer": trainer_cfg.to_dict(),
            "model_hyper": model_hyper, "resumes": 0,
        }
        if args.algo == "dqn":
            cfg.update(recipe=recipe.name, recipe_settings=recipe.to_dict(),
                       eval_profile=recipe.eval_profile or profile)
        args.out.mkdir(parents=True, exist_ok=True)
        if (args.out / "model.pt").exists():
            print(f"navhd train: {args.out} already holds a run; use --resume {args.out} or "
                  "another --out", file=sys.stderr)
            return 2
        if args.algo == "dqn":
            return _train_dqn(cfg, args.out, progress=not args.no_progress)
        return _train_imitation(cfg, args.out, progress=not args.no_progress)
    except (KeyError, TypeError, ValueError, CheckpointError) as exc:
        print(f"navhd train: {exc}", file=sys.stderr)
        return 2


def _write_config(out: Path, cfg: dict[str, Any]) -> None:
    tmp = out / "config.yaml.tmp"
    tmp.write_text(yaml.safe_dump(cfg, sort_keys=False))
    tmp.replace(out / "config.yaml")


def _train_dqn(cfg: dict[str, Any], out: Path, progress: bool, ckpt=None) -> int:
    from navhd.progress import progress as progress_bar

    seed = cfg["seed"]
    _seed_everything(seed + 7919 * cfg["resumes"])
    trainer_cfg = DQNConfig.from_dict(cfg["trainer"])
    layout = _layout_for(cfg)
    # a resumed run's envs start afresh (their state is not in the checkpoint): new seeds
    env = make_vector_env(trainer_cfg.num_envs, seed + 7919 * cfg["resumes"], env=cfg["env"],
                          profile=cfg["profile"], layout=layout)
    layout = getattr(env, "layout", layout)  # the sim's default layout when --sensors is unset
    eval_env = make_vector_env(cfg["eval_episodes"], seed + 10_000, env=cfg["env"],
                               profile=cfg.get("eval_profile", cfg["profile"]), layout=layout)
    settings = cfg.get("recipe_settings", {})
    select = bool(settings.get("select_best"))
    best = _read_best(out) if select and ckpt is not None else None
    candidates = None
    if select and settings.get("revalidate_top"):
        from navhd_bringup.revalidate import Candidates

        candidates = Candidates(out, int(settings["revalidate_top"]))
    d = int(env.single_observation_space.shape[0])
    k = int(env.single_action_space.n)
    if ckpt is None:
        torch.manual_seed(seed)
        model = build(cfg["model"], d=d, k=k, **cfg["model_hyper"])
        cfg["model_hyper_full"] = dict(model.hyper)
        _write_config(out, cfg)
    else:
        model = ckpt.build_model()
        if model.d != d:
            raise CheckpointError(f"checkpoint model has {model.d} sensors, the env has {d}")
    trainer = DQNTrainer(model, trainer_cfg, seed=seed)
    wall_before = 0.0
    if ckpt is not None:
        trainer.load_state_dict(ckpt.trainer_state["dqn"])
        wall_before = ckpt.trainer_state["wall_s"]
    elif cfg["data"]:
        from navhd.learn.files import load_transitions

        trainer.observe(load_transitions(cfg["data"]))
    metrics = MetricsCSV(out / "metrics.csv", DQN_COLUMNS,
                         keep_until_episode=trainer.episodes if ckpt is not None else None)
    if candidates is not None and ckpt is not None:
        candidates.drop_after(trainer.episodes)
    tb = _tb_writer(out, purge_step=trainer.episodes if ckpt is not None else None)
    t0 = time.perf_counter()
    bar = progress_bar(cfg["episodes"], initial=trainer.episodes, enabled=progress, unit="ep",
                       desc="train")
    recent: list[float] = []
    history = getattr(model, "history", 1)

    def save() -> None:
        state = {"dqn": trainer.state_dict(), "wall_s": wall_before + time.perf_counter() - t0}
        save_checkpoint(out / "model.pt", model_name=cfg["model"], hyper=model.hyper,
                        layout=layout, model=model, optimizer=trainer.optimizer,
                        trainer_state=state, extra={"config": cfg})

    def snapshot(path: Path, episode: int) -> None:
        save_checkpoint(path, model_name=cfg["model"], hyper=model.hyper, layout=layout,
                        model=model, extra={"config": cfg, "episode": episode})

    def select_from(row: dict[str, Any]) -> None:
        """The evaluation `row` of the weights in `model` is a candidate for best.pt."""
        nonlocal best
        if select and (best is None or row["eval_distance_mean"] > best["eval_distance_mean"]):
            best = _keep_best(out, row)
        if candidates is not None:
            candidates.offer(row, lambda path: snapshot(path, row["episode"]))

    if ckpt is not None:
        # model.pt is written at an evaluation, before best.pt and the candidate snapshot: a kill
        # between them is caught up here, from model.pt's own weights (a no-op otherwise)
        row = metrics.evaluation_at(trainer.episodes)
        if row is not None:
            select_from(row)

    def on_eval() -> None:
        stats = evaluate(lambda o: trainer.act(o, 0.0), eval_env, cfg["eval_episodes"],
                         seed=seed + 10_000, history=history)
        row = {
            "episode": trainer.episodes, "env_steps": trainer.env_steps,
            "updates": trainer.updates,
            "wall_s": round(wall_before + time.perf_counter() - t0, 3),
            "eval_reward_mean": stats["reward_mean"], "eval_reward_std": stats["reward_std"],
            "eval_distance_mean": stats["distance_mean"],
            "eval_distance_std": stats["distance_std"], "eval_collisions": stats["collisions"],
            "epsilon": round(trainer.epsilon, 6),
        }
        metrics.append(row)
        for key in ("eval_reward_mean", "eval_distance_mean", "epsilon"):
            tb.add_scalar(key, row[key], trainer.episodes)
        save()
        select_from(row)
        bar.set_postfix(eval_reward=f"{stats['reward_mean']:.1f}")

    def on_episode(stats) -> None:
        recent.append(stats.reward)
        bar.update(1)
        if len(recent) >= 20:
            bar.set_postfix(reward=f"{np.mean(recent):.1f}", eps=f"{trainer.epsilon:.2f}")
            tb.add_scalar("train_reward", float(np.mean(recent)), trainer.episodes)
            recent.clear()

    if ckpt is None:
        on_eval()  # episode 0: the untrained policy, the baseline every later row compares to
    train_loop(trainer, env, episodes=cfg["episodes"], seed=seed + 7919 * cfg["resumes"],
               eval_every=cfg["eval_every"], on_eval=on_eval, on_episode=on_episode)
    last = _last_episode(out / "metrics.csv")
    if last != trainer.episodes:
        on_eval()
    if candidates is not None:
        _revalidate(cfg, out, candidates, layout=layout)
    bar.close()
    tb.close()
    env.close()
    eval_env.close()
    return 0


def _revalidate(cfg: dict[str, Any], out: Path, candidates: Any, layout: Any) -> None:
    from navhd_bringup.revalidate import REVALIDATION_SEED_OFFSET, play

    settings = cfg["recipe_settings"]
    episodes = int(settings["revalidate_episodes"])
    seed = cfg["seed"] + REVALIDATION_SEED_OFFSET
    profile = cfg.get("eval_profile", cfg["profile"])
    best = candidates.revalidate(
        out, lambda path: play(path, episodes, seed, cfg["env"], profile, layout),
        rule=settings["selection_rule"])
    print(f"navhd train: best.pt = episode {best['episode']} "
          f"({best['revalidation_distance_mean']:.2f} m on {episodes} re-validation worlds)",
          file=sys.stderr)


def _read_best(out: Path) -> dict[str, Any] | None:
    path = out / "best.json"
    return json.loads(path.read_text()) if path.exists() and (out / "best.pt").exists() else None


def _keep_best(out: Path, row: dict[str, Any]) -> dict[str, Any]:
    """best.pt := the model.pt just written, and best.json says why."""
    from navhd_bringup.revalidate import write_best

    best = {"episode": row["episode"], "eval_distance_mean": row["eval_distance_mean"],
            "eval_reward_mean": row["eval_reward_mean"], "rule": SELECTION_RULE}
    write_best(out, out / "model.pt", best)
    return best


def _last_episode(path: Path) -> int | None:
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    return int(rows[-1]["episode"]) if rows else None


def _resume(args: argparse.Namespace) -> int:
    out = args.resume
    cfg_path, ckpt_path = out / "config.yaml", out / "model.pt"
    if not cfg_path.exists() or not ckpt_path.exists():
        print(f"navhd train: {out} has no config.yaml and model.pt to resume from",
              file=sys.stderr)
        return 2
    cfg = yaml.safe_load(cfg_path.read_text())
    if cfg["algo"] != "dqn":
        print("navhd train: only DQN runs resume (imitation runs are short: rerun them)",
              file=sys.stderr)
        return 2
    ckpt = load_checkpoint(ckpt_path)
    for stale in out.glob(".model.pt.*.tmp"):  # a save the kill interrupted; model.pt is whole
        stale.unlink()
    if ckpt.trainer_state is None or "dqn" not in ckpt.trainer_state:
        raise CheckpointError(f"{ckpt_path}: holds no trainer state to resume from")
    if args.episodes is not None:
        cfg["episodes"] = args.episodes  # `--resume DIR --episodes N` extends a finished run
    cfg["resumes"] = int(cfg.get("resumes", 0)) + 1
    _write_config(out, cfg)
    return _train_dqn(cfg, out, progress=not args.no_progress, ckpt=ckpt)


def _train_imitation(cfg: dict[str, Any], out: Path, progress: bool) -> int:
    from navhd.learn.files import load_imitation
    from navhd.learn.offline import new_imitation_model
    from navhd.learn.rollouts import collect_demonstrations
    from navhd.progress import progress as progress_bar

    seed = cfg["seed"]
    _seed_everything(seed)
    trainer_cfg = ImitationConfig.from_dict(cfg["trainer"])
    layout = _layout_for(cfg)
    env = None
    history = int(cfg["model_hyper"].get("history", 3)) if cfg["model"] == "navhd-perm" else 1
    if cfg["data"]:
        if history > 1:
            raise ValueError("navhd-perm needs whole episodes to stack frames: train it on the "
                             "live demonstrator (no --data)")
        # The sim evaluates with `layout` (8 sensors without --sensors): a file must match it.
        width = None
        if cfg["env"] == SIM:
            width = len(layout) if layout is not None else len(sim_layout(None))
        data = load_imitation(cfg["data"], width=width)
    else:
        env = make_vector_env(8, seed, env=cfg["env"], profile=cfg["profile"], layout=layout)
        layout = getattr(env, "layout", layout)
        data = collect_demonstrations(env, make_demonstrator(cfg["env"], layout),
                                      cfg["episodes"], seed, history=history)
    model = new_imitation_model(cfg["model"], data.obs.shape[1] // history, seed,
                                cfg["model_hyper"])
    cfg["model_hyper_full"] = dict(model.hyper)
    cfg["pairs"] = len(data)
    _write_config(out, cfg)
    trainer = ImitationTrainer(model, trainer_cfg, seed=seed)
    metrics = MetricsCSV(out / "metrics.csv", IMITATION_COLUMNS)
    tb = _tb_writer(out)
    t0 = time.perf_counter()
    bar = progress_bar(trainer_cfg.max_epochs, enabled=progress, unit="epoch", desc="train")

    def on_epoch(row: dict[str, float]) -> None:
        metrics.append({**row, "wall_s": round(time.perf_counter() - t0, 3)})
        for key in ("train_loss", "val_loss", "val_acc"):
            tb.add_scalar(key, row[key], row["epoch"])
        bar.update(1)
        bar.set_postfix(val_acc=f"{row['val_acc']:.3f}")

    result = trainer.fit(data, on_epoch=on_epoch)
    bar.close()
    final = {"epoch": result["epochs"], "wall_s": round(time.perf_counter() - t0, 3),
             "train_acc": result["train_acc"], "test_acc": result["test_acc"],
             "val_loss": result["val_loss"]}
    sim_stats = None
    try:
        eval_env = make_vector_env(cfg["eval_episodes"], seed + 10_000, env=cfg["env"],
                                   profile=cfg["profile"], layout=layout)
    except ImportError as exc:  # data from bags, no simulator installed: accuracy only
        print(f"navhd train: no simulator to evaluate in ({exc})", file=sys.stderr)
    else:
        policy_act = _greedy(model)
        sim_stats = evaluate(policy_act, eval_env, cfg["eval_episodes"], seed=seed + 10_000,
                             history=getattr(model, "history", 1))
        final.update(episode=0, env_steps=0, epsilon=0.0,
                     eval_reward_mean=sim_stats["reward_mean"],
                     eval_reward_std=sim_stats["reward_std"],
                     eval_distance_mean=sim_stats["distance_mean"])
        eval_env.close()
    metrics.append(final)
    tb.close()
    save_checkpoint(out / "model.pt", model_name=cfg["model"], hyper=model.hyper, layout=layout,
                    model=model, trainer_state={"imitation": result},
                    extra={"config": cfg})
    summary = {**result, "eval": sim_stats}
    (out / "result.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps({"train_acc": result["train_acc"], "test_acc": result["test_acc"],
                      "confusion": result["confusion"], "eval": sim_stats}))
    if env is not None:
        env.close()
    return 0


def _greedy(model: torch.nn.Module):
    def act(obs: np.ndarray) -> np.ndarray:
        model.eval()
        with torch.inference_mode():
            return model(torch.from_numpy(obs)).argmax(1).numpy()
    return act
