"""`tether run SCENARIO`: validate, run, write the run directory, summarise."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from rich.console import Console

from tether_core.errors import TetherError
from tether_orchestrator.inprocess import run_inprocess
from tether_orchestrator.summary import print_summary, progress_bar
from tether_world.rundir import RunDirectory

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of `tether run`."""
    parser.add_argument("scenario", type=Path, help="scenario file (YAML or JSON)")
    parser.add_argument(
        "--out", type=Path, default=None,
        help="run directory to write (default: runs/NAME-YYYYmmdd-HHMMSS)",
    )
    parser.add_argument(
        "--inprocess", action="store_true",
        help="run world and agents in this process with no bus (the reference run)",
    )
    parser.add_argument("--force", action="store_true", help="overwrite a run already in --out")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no summary")


def default_out(name: str) -> Path:
    """runs/NAME-TIME, with a suffix if two runs start in the same second."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = Path("runs") / f"{name}-{stamp}"
    k = 1
    while path.exists():
        k += 1
        path = Path("runs") / f"{name}-{stamp}-{k}"
    return path


def main(args: argparse.Namespace) -> int:
    """Run the scenario; exit 0 when every tick ran, 2 on bad input, 130 on Ctrl-C."""
    from tether_schemas.loading import load_scenario

    err = Console(stderr=True)
    try:
        scenario = load_scenario(args.scenario)
        out = args.out or default_out(scenario.name)
        run = RunDirectory.create(out, force=args.force)
    except TetherError as exc:
        for line in str(exc).splitlines():
            err.print(line, markup=False, highlight=False)
        return EXIT_BAD_INPUT
    with progress_bar(scenario.name, enabled=not args.quiet) as progress:
        _, outcome = run_inprocess(scenario, run, progress)
    if not args.quiet:
        print_summary(outcome.metrics, out)
    if outcome.status == "interrupted":
        print(f"Interrupted at tick {outcome.metrics['ticks']}; the run directory holds "
              f"every tick up to it: {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0
