"""`navhd`: the command line users see.

Each subcommand lives in its own module under `navhd_bringup.cli` and exposes
`add_arguments(parser)` and `run(args) -> int`. Modules are imported only when their subcommand
runs, so `navhd --help` stays fast and a missing optional dependency breaks only its command.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "train": ("navhd_bringup.cli.train", "train a model (imitation or Double DQN)"),
    "eval": ("navhd_bringup.cli.evaluate", "evaluate a checkpoint in the simulator, print JSON"),
    "render": ("navhd_bringup.cli.render", "render an episode of a policy to GIF and PNG"),
    "export": ("navhd_bringup.cli.export", "quantize a checkpoint for the Cortex-M4 firmware"),
    "bringup": ("navhd_bringup.cli.bringup", "start a scenario's nodes as separate processes"),
    "record": ("navhd_bringup.cli.record", "record a demonstrator or teleop dataset to rosbag2"),
    "demo": ("navhd_bringup.cli.demo", "the main job: closed-loop sim + policy run, bag, summary"),
    "demo-hil": ("navhd_bringup.cli.demo_hil", "the sim around the real firmware under QEMU: "
                 "bag, summary, agreement, latency"),
    "adapt": ("navhd_bringup.cli.adapt", "the robot's on-board learning: on, off, rollback, "
              "status, read its model back"),
    "keys": ("navhd_bringup.cli.keys", "model signing keys and the zenoh link's certificates"),
    "experiment": ("navhd_bringup.cli.experiment", "run the paper's experiments to results/NAME"),
    "report": ("navhd_bringup.cli.report", "write docs/RESULTS.md and plots from results/"),
    "fleet": ("navhd_bringup.cli.fleet", "a zenoh router, one learner and N simulated actors"),
}


def _build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="navhd", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    wanted = argv[0] if argv and argv[0] in SUBCOMMANDS else None
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text)
        if name == wanted:
            importlib.import_module(module_name).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _build_parser(argv).parse_args(argv)
    module = importlib.import_module(SUBCOMMANDS[args.command][0])
    return int(module.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
