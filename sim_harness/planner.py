"""Which grasp planner a harness command sends its frames to: `--server URL` (a running service), `--serve
MODEL_DIR` (a service started for the run by `service.launcher`, its log in the run's output folder) or, where
the command offers it, `--oracle` (the simulator's ground truth behind the same HTTP API).

One place for these flags and for opening the planner they name, so every command reads and starts it alike. It
must not plan anything itself: the commands reach every planner through `client/` over HTTP.
"""
from __future__ import annotations

import argparse
from contextlib import ExitStack

from service.launcher import ServiceProcess
from sim_harness.oracle import OracleService


def add_planner_arguments(parser: argparse.ArgumentParser, oracle_help: str | None = None) -> None:
    """`--server` | `--serve` (| `--oracle`, offered when `oracle_help` says what it checks), one of them required."""
    planner = parser.add_mutually_exclusive_group(required=True)
    planner.add_argument("--server", help="URL of a running grasp service, e.g. http://127.0.0.1:8000")
    planner.add_argument("--serve", metavar="MODEL_DIR",
                         help="start `python -m service --models MODEL_DIR` on a free loopback port for the run")
    if oracle_help is not None:
        planner.add_argument("--oracle", action="store_true", help=oracle_help)


def open_planner(args: argparse.Namespace, stack: ExitStack) -> tuple[str, OracleService | None]:
    """The planner's URL and, with `--oracle`, the oracle to hand each scene's truth to; both live as long as
    `stack`. A served model logs to `args.out/service.log`."""
    oracle = stack.enter_context(OracleService()) if getattr(args, "oracle", False) else None
    if args.serve:
        return stack.enter_context(ServiceProcess(args.serve, args.out / "service.log")).url, oracle
    return (oracle.url if oracle is not None else args.server), oracle


def planner_name(args: argparse.Namespace) -> str:
    """What a run's summary records as its planner: "oracle", the served folder or the server's URL."""
    return "oracle" if getattr(args, "oracle", False) else args.serve or args.server
