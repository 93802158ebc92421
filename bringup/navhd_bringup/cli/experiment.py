"""`navhd experiment NAME [NAME ...]`: run the paper's experiments to CSVs under results/NAME/.

NAME is a spec in bringup/config/experiments/ (fig4a, ..., table4), a path to a spec YAML, or
`all`. A rerun skips what is complete, resumes what a kill interrupted and extends runs whose
episode target grew; `--episodes N` caps this pass (a later pass without it extends the runs),
`--seeds K` takes the first K seeds, `--smoke` runs everything tiny into results-smoke/.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from navhd_bringup.experiments import schema


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help="experiment specs to run (or `all`)")
    parser.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                        help="processes at a time (default: 2, this machine's cores)")
    parser.add_argument("--episodes", type=int, metavar="N",
                        help="cap every dqn stage at N episodes for this pass")
    parser.add_argument("--seeds", type=int, metavar="K", help="only the first K seeds")
    parser.add_argument("--smoke", action="store_true",
                        help="everything tiny (a few episodes, one seed), into results-smoke/")
    parser.add_argument("--results-dir", type=Path, metavar="DIR",
                        help=f"where results go (default: {schema.RESULTS_DIR}/, or "
                             "results-smoke/ with --smoke)")
    parser.add_argument("--dry-run", action="store_true",
                        help="print what each run would do now, run nothing")
    parser.add_argument("--list", action="store_true", help="list the experiment specs")
    parser.add_argument("--log-every", type=float, default=30.0, metavar="S",
                        help="seconds between progress lines when stderr is not a terminal")


def run(args: argparse.Namespace) -> int:
    from navhd_bringup.experiments.plan import Pass
    from navhd_bringup.experiments.runner import Runner
    from navhd_bringup.experiments.spec import SpecError, available_specs, load_spec

    if args.list:
        for name in available_specs():
            spec = load_spec(name)
            print(f"{name:8} {spec.figure:10} {spec.title}")
        return 0
    if not args.names:
        print("navhd experiment: name an experiment (or `all`, or --list)", file=sys.stderr)
        return 2
    for flag in ("jobs", "episodes", "seeds"):
        value = getattr(args, flag)
        if value is not None and value < 1:
            print(f"navhd experiment: --{flag} must be >= 1, got {value}", file=sys.stderr)
            return 2
    names = available_specs() if args.names == ["all"] else args.names
    results = args.results_dir or (Path("results-smoke") if args.smoke else schema.RESULTS_DIR)
    if args.smoke and results.resolve() == schema.RESULTS_DIR.resolve():
        print("navhd experiment: --smoke never writes into the real results/; pick another "
              "--results-dir", file=sys.stderr)
        return 2
    opts = Pass(results=results, smoke=args.smoke, seeds=args.seeds, episodes=args.episodes)
    try:
        runner = Runner(names, opts, jobs=args.jobs, log_every=args.log_every)
        if args.dry_run:
            problems = runner.check()
            for line in problems + runner.describe():
                print(line)
            return 2 if problems else 0
        return runner.run()
    except SpecError as exc:
        print(f"navhd experiment: {exc}", file=sys.stderr)
        return 2
