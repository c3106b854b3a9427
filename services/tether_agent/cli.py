"""`tether agent` (one agent) and `tether agents` (an agent host), started by `tether run`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tether_bus.config import ZenohOptions, add_zenoh_arguments


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run", required=True, help="run id: every key starts with tether/RUN/")
    parser.add_argument("--scenario", type=Path, required=True,
                        help="scenario file; the agent takes only its own task parameters")
    add_zenoh_arguments(parser)


def add_agent_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--id", required=True, help="the agent's id")
    _common(parser)


def add_host_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ids", nargs="+", required=True, help="the ids of the hosted agents")
    parser.add_argument("--host", default=None, metavar="HOST",
                        help="the per-host wire mode: take the agents' readings in one message "
                             "per tick on hosts/HOST/sensor and answer on hosts/HOST/command "
                             "(the world's hosts are h0, h1, ... of --agents-per-host agents)")
    _common(parser)


def _serve(args: argparse.Namespace, ids: list[str], host: str | None = None) -> int:
    from tether_agent.host import run_host
    from tether_agent.registry import load_checked
    from tether_bus.process import service_setup
    from tether_core.errors import InputError, TetherError

    service_setup()
    try:
        scenario, _ = load_checked(args.scenario)
        run_host(scenario, args.run, ids, ZenohOptions.from_args(args), host=host)
    except TetherError as exc:  # a bad scenario, or a controller that cannot be built
        print(f"tether agent {' '.join(ids[:3])}: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, InputError) else 1
    return 0


def agent_main(args: argparse.Namespace) -> int:
    return _serve(args, [args.id])


def host_main(args: argparse.Namespace) -> int:
    return _serve(args, list(args.ids), args.host)
