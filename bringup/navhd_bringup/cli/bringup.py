"""`navhd bringup SCENARIO`: start the scenario's nodes as processes (see navhd_bringup.runner)."""

from navhd_bringup.runner import add_arguments, run_from_args

__all__ = ["add_arguments", "run"]


def run(args) -> int:
    return run_from_args(args)
