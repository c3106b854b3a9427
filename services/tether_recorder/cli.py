"""`tether recorder`: record one run to Rerun (normally started by `tether run`).

Live: ``tether recorder --run RUN --out DIR`` subscribes to the run's world state
and events and writes DIR/recording.rrd (scenario from DIR/scenario.json unless
--scenario). From a finished run directory, with no bus:
``tether recorder --from-run DIR``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tether_bus.config import ZenohOptions, add_zenoh_arguments
from tether_recorder.options import ViewerOptions, add_viewer_arguments

EXIT_BAD_INPUT = 2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--run", help="run id of a live run: every key starts with tether/RUN/")
    source.add_argument("--from-run", type=Path, metavar="DIR",
                        help="record a finished run directory instead (no bus)")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="the run directory (with --run); the recording goes to "
                             "DIR/recording.rrd")
    parser.add_argument("--scenario", type=Path, default=None, metavar="FILE",
                        help="the resolved scenario (default: DIR/scenario.json)")
    parser.add_argument("--rrd", type=Path, default=None, metavar="FILE",
                        help="where to write the recording (default: DIR/recording.rrd)")
    add_viewer_arguments(parser, foxglove=True)
    add_zenoh_arguments(parser)


def main(args: argparse.Namespace) -> int:
    """0 when the recording was written and closed, 2 on bad input."""
    from tether_core.errors import TetherError

    try:
        viewer = ViewerOptions.from_args(args)
    except ValueError as exc:
        print(f"tether recorder: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.from_run is not None and viewer.foxglove:
        print("tether recorder: --viewer foxglove streams a live run; a finished one is "
              f"served by `tether view {args.from_run} --foxglove`", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.from_run is not None:
        from tether_recorder.offline import record_run_dir

        try:
            rrd = record_run_dir(args.from_run, args.rrd, viewer)
        except TetherError as exc:
            print(f"tether recorder: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        print(f"recorder: recording saved to {rrd}")
        return 0
    return _live(args, viewer)


def _live(args: argparse.Namespace, viewer: ViewerOptions) -> int:
    from tether_bus.process import service_setup
    from tether_core.errors import TetherError
    from tether_recorder.service import record
    from tether_schemas.loading import load_scenario

    if args.out is None and (args.scenario is None or args.rrd is None):
        print("tether recorder: --run needs --out DIR (or both --scenario and --rrd)",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    scenario_file = args.scenario or args.out / "scenario.json"
    rrd = args.rrd or args.out / "recording.rrd"
    try:
        scenario = load_scenario(scenario_file)
    except TetherError as exc:
        print(f"tether recorder: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    service_setup()
    log_dir = args.out / "logs" if args.out is not None else None
    return record(scenario, args.run, rrd, ZenohOptions.from_args(args), viewer, log_dir,
                  run_dir=args.out)
