"""Command line of the simulation package: `python -m sim_harness <command> --help`.

Each command is a module with `add_arguments(parser)` and `run(args) -> exit code`; its docstring's
first paragraph is its help text. Register a new command by adding its module to COMMANDS.
"""
from __future__ import annotations

import argparse
import sys
from types import ModuleType

from sim_harness import calibrate, clutter, dataset, replay, robustness, trials, verify, widths

COMMANDS: dict[str, ModuleType] = {
    "dataset": dataset, "trials": trials, "replay": replay, "verify": verify, "widths": widths,
    "calibrate": calibrate, "robust-labels": robustness, "clutter": clutter,
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_harness",
                                     description="PyBullet tools: synthetic grasp datasets and closed-loop trials.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in COMMANDS.items():
        doc = (module.__doc__ or "").strip()
        summary = doc.split("\n\n")[0].replace("\n", " ")
        command = sub.add_parser(name, help=summary.split(": ", 1)[-1], description=doc,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(command)
        command.set_defaults(func=module.run)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
