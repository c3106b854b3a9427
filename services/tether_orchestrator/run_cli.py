"""`tether run SCENARIO`: validate, run (distributed by default), write the run directory."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from rich.console import Console

from tether_bus.config import ZenohOptions, add_zenoh_arguments
from tether_core.errors import SimulationError, TetherError
from tether_orchestrator.summary import print_summary, progress_bar
from tether_world.rundir import RunDirectory
from tether_world.simulation import RunOutcome

EXIT_FAILED = 1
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
    parser.add_argument(
        "--agents-per-process", type=int, default=1, metavar="N",
        help="agents per agent process; N > 1 starts agent hosts (default 1)",
    )
    parser.add_argument(
        "--startup-timeout", type=float, default=30.0, metavar="S",
        help="seconds to wait for every service's liveliness token (default 30)",
    )
    parser.add_argument("--force", action="store_true", help="overwrite a run already in --out")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no summary")
    add_zenoh_arguments(parser)


def default_out(name: str) -> Path:
    """runs/NAME-TIME, with a suffix if two runs start in the same second."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = Path("runs") / f"{name}-{stamp}"
    k = 1
    while path.exists():
        k += 1
        path = Path("runs") / f"{name}-{stamp}-{k}"
    return path


def _say(console: Console, text: str) -> None:
    for line in text.splitlines():
        console.print(line, markup=False, highlight=False)


def main(args: argparse.Namespace) -> int:
    """Exit 0 when every tick ran, 1 if the run failed, 2 on bad input, 130 on Ctrl-C."""
    from tether_schemas.loading import load_scenario

    err = Console(stderr=True)
    if args.agents_per_process < 1:
        _say(err, "--agents-per-process: expected a whole number >= 1, "
                  f"got {args.agents_per_process}")
        return EXIT_BAD_INPUT
    try:
        scenario = load_scenario(args.scenario)
        out = args.out or default_out(scenario.name)
        run = RunDirectory.create(out, force=args.force)
    except TetherError as exc:
        _say(err, str(exc))
        return EXIT_BAD_INPUT
    try:
        with progress_bar(scenario.name, enabled=not args.quiet) as progress:
            outcome = _run(args, scenario, run, progress)
    except KeyboardInterrupt:
        _say(err, f"Interrupted; the run directory records how far it got: {out}")
        return EXIT_INTERRUPTED
    except SimulationError as exc:
        _say(err, f"The run failed: {exc}")
        _say(err, f"Run directory: {out}")
        return EXIT_FAILED
    if not args.quiet:
        print_summary(outcome.metrics, out)
    if outcome.status == "interrupted":
        _say(err, f"Interrupted at tick {outcome.metrics['ticks']}; the run directory holds "
                  f"every tick up to it: {out}")
        return EXIT_INTERRUPTED
    if outcome.status != "completed":
        _say(err, f"The run {outcome.status} at tick {outcome.metrics['ticks']}: "
                  f"{outcome.metrics.get('stop_reason', '')}")
        return EXIT_FAILED
    return 0


def _run(args: argparse.Namespace, scenario, run: RunDirectory, progress) -> RunOutcome:  # type: ignore[no-untyped-def]
    if args.inprocess:
        from tether_orchestrator.inprocess import run_inprocess

        return run_inprocess(scenario, run, progress)[1]
    from tether_orchestrator.distributed import run_distributed

    return run_distributed(
        scenario, run, ZenohOptions.from_args(args),
        agents_per_process=args.agents_per_process,
        startup_timeout=args.startup_timeout,
        progress=progress,
    )
