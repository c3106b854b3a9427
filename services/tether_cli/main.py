"""The `tether` command line: one subcommand per verb.

Two kinds of subcommand:

- `COMMANDS` are defined here (validate, schema);
- `MODULE_COMMANDS` live in their own package and follow one convention: a
  module with `add_arguments(parser)` and `main(args) -> int`. The module is
  imported only when its command runs, so `tether validate` loads neither
  Zenoh nor Rerun, and `tether --help` works where they are missing. To add a
  command, add a row.

Exit codes: 0 success, 2 bad input (a scenario's problems are printed one a
line, `FILE: path: message`), 1 other expected failures, 130 Ctrl-C. Only
TetherError is caught; any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Callable
from typing import NamedTuple

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


class Command(NamedTuple):
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    handler: Callable[[argparse.Namespace], int]


class ModuleCommand(NamedTuple):
    help: str
    module: str
    add_arguments: str = "add_arguments"
    main: str = "main"


# -- validate ---------------------------------------------------------------------------


def _configure_validate(p: argparse.ArgumentParser) -> None:
    p.add_argument("files", nargs="+", metavar="FILE", help="scenario files (.yaml or .json)")


def _validate(args: argparse.Namespace) -> int:
    from tether_agent.registry import load_checked
    from tether_core.errors import InputError, TetherError

    status = EXIT_OK
    for name in args.files:
        try:
            s, chosen = load_checked(name, resources=True)
        except InputError as e:
            for line in e.lines():
                print(line, file=sys.stderr)
            status = EXIT_BAD_INPUT
        except TetherError as e:
            print(f"{name}: {e}", file=sys.stderr)
            status = EXIT_BAD_INPUT
        else:
            laws = ", ".join(dict.fromkeys(c.use for c in chosen))
            plants = ", ".join(dict.fromkeys(s.dynamics_of(i)[0] for i in range(len(s.agents))))
            print(f"{name}: ok ({len(s.agents)} agents, {s.time.ticks} ticks, "
                  f"task {s.task.kind}, controllers {laws}, plants {plants})")
    return status


# -- schema -----------------------------------------------------------------------------


def _configure_schema(p: argparse.ArgumentParser) -> None:
    p.add_argument("--wire", action="store_true",
                   help="the JSON Schema of every message on the bus instead (msgpack on the "
                        "wire; docs/agents.md)")


def _schema(args: argparse.Namespace) -> int:
    import json

    from tether_schemas import scenario_json_schema
    from tether_schemas.wire import wire_json_schema

    print(json.dumps(wire_json_schema() if args.wire else scenario_json_schema(), indent=2))
    return EXIT_OK


# -- the table --------------------------------------------------------------------------

COMMANDS: dict[str, Command] = {
    "validate": Command(
        "check scenario files (schema, cross-field rules, random placement) and say what "
        "is wrong, field by field",
        _configure_validate,
        _validate,
    ),
    "schema": Command("print the JSON Schema of scenario files (--wire: of the bus's "
                      "messages)", _configure_schema, _schema),
}

MODULE_COMMANDS: dict[str, ModuleCommand] = {
    "run": ModuleCommand("run a scenario and leave a run directory",
                         "tether_orchestrator.run_cli"),
    "sweep": ModuleCommand("run a scenario for many placement seeds (a one-cell campaign, in "
                           "process); success rate", "tether_campaign.sweep"),
    "campaign": ModuleCommand("run a scenario over a parameter grid x placement seeds on Dask "
                              "(a local cluster or --scheduler); results.parquet, summary.md",
                              "tether_campaign.cli"),
    "controllers": ModuleCommand("list the installed controllers and their parameters",
                                 "tether_agent.catalog"),
    "dynamics": ModuleCommand("list the installed plants (dynamics), their state, controls "
                              "and parameters", "tether_plants.catalog"),
    "new-controller": ModuleCommand("write a new controller package to start from: "
                                    "DIR/NAME/ with its entry point, law, scenario and tests",
                                    "tether_agent.template"),
    "ctl": ModuleCommand("operate a distributed run: pause, resume, step N, rate, status, stop",
                         "tether_orchestrator.ctl"),
    "router": ModuleCommand("a Zenoh router for runs across machines; logs who connects",
                            "tether_router.cli"),
    "finish": ModuleCommand("write the run directory of a crashed run from its tick log",
                            "tether_world.recover"),
    "replay": ModuleCommand("feed what an agent's sensor read in a recorded run to its "
                            "controller (or --use another) and compare the commands, bit "
                            "for bit", "tether_orchestrator.replay"),
    "world": ModuleCommand("the world service of one run (started by tether run)",
                           "tether_world.cli"),
    "agent": ModuleCommand("one agent process (started by tether run)", "tether_agent.cli",
                           "add_agent_arguments", "agent_main"),
    "agents": ModuleCommand("an agent host: many agents in one process (started by tether run)",
                            "tether_agent.cli", "add_host_arguments", "host_main"),
    "recorder": ModuleCommand("record a run to Rerun: DIR/recording.rrd and live viewers "
                              "(Rerun's, or Foxglove's over WebSocket; started by tether run)",
                              "tether_recorder.cli"),
    "view": ModuleCommand("open a run's recording in the Rerun viewer (or the web viewer), "
                          "or serve a finished run to Foxglove (--foxglove)",
                          "tether_recorder.view"),
    "plot": ModuleCommand("write the paper's figures of a run as PNG files",
                          "tether_figures.cli", "add_plot_arguments", "plot_main"),
    "field": ModuleCommand("render an agent's potential field phi_i as a PNG and into Rerun",
                           "tether_figures.cli", "add_field_arguments", "field_main"),
    "export": ModuleCommand("write a finished run as Parquet (pandas, polars) or MCAP "
                            "(Foxglove)", "tether_export.cli"),
}


def _describe(text: str) -> str:
    return text[0].upper() + text[1:] + "."


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser; module commands appear in --help but are configured lazily."""
    parser = argparse.ArgumentParser(
        prog="tether",
        description="Tether: co-simulation of decentralized multi-agent control under "
        "network-connectivity constraints. See 'tether COMMAND --help'.",
        epilog="exit codes: 0 success, 2 bad input (problems printed as FILE: path: message), "
        "1 other failures, 130 interrupted",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, cmd in COMMANDS.items():
        p = sub.add_parser(name, help=cmd.help, description=_describe(cmd.help))
        cmd.configure(p)
        p.set_defaults(handler=cmd.handler)
    for name, mod in MODULE_COMMANDS.items():
        sub.add_parser(name, help=mod.help, add_help=False)  # parsed by _run_module
    return parser


def command_parser(name: str) -> argparse.ArgumentParser:
    """The parser of one module command (ModuleNotFoundError if its package is missing)."""
    spec = MODULE_COMMANDS[name]
    module = importlib.import_module(spec.module)
    parser = argparse.ArgumentParser(prog=f"tether {name}", description=_describe(spec.help))
    getattr(module, spec.add_arguments)(parser)
    return parser


def parse(argv: list[str]) -> argparse.Namespace:
    """``tether ARGV``'s arguments as the command would take them (SystemExit as argparse's
    for bad ones): for tests that check the commands the docs show."""
    if argv and argv[0] in MODULE_COMMANDS:
        return command_parser(argv[0]).parse_args(argv[1:])
    return build_parser().parse_args(argv)


def _run_module(name: str, argv: list[str]) -> int:
    spec = MODULE_COMMANDS[name]
    try:
        parser = command_parser(name)
    except ModuleNotFoundError as e:  # an incomplete installation, not a bug in Tether
        what = spec.module if spec.module.startswith(e.name or "\0") else f"package {e.name!r}"
        print(f"tether: '{name}' is not available: {what} is not installed", file=sys.stderr)
        return EXIT_FAILURE
    args = parser.parse_args(argv)
    module = importlib.import_module(spec.module)
    return int(getattr(module, spec.main)(args))


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("tether-cosim")
    except PackageNotFoundError:
        return "unknown"


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `tether` console script; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        if argv and argv[0] in MODULE_COMMANDS:
            return _run_module(argv[0], argv[1:])
        args = build_parser().parse_args(argv)
        handler: Callable[[argparse.Namespace], int] = args.handler
        return handler(args)
    except SystemExit as e:  # argparse: --help, --version, usage errors
        return e.code if isinstance(e.code, int) else EXIT_FAILURE if e.code else EXIT_OK
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # `tether schema | head`: the reader left; exit quietly, as other tools do.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
