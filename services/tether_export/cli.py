"""`tether export DIR --format parquet|mcap [--out FILE]`: a finished run directory as
files for other tools. Parquet (tether_export.to_parquet): the trajectory in long form in
FILE (default DIR/trajectory.parquet) and the per-tick metrics in STEM.metrics.parquet
beside it. MCAP (tether_export.to_mcap): the run for Foxglove, FILE default
DIR/recording.mcap. Exit 0 done, 2 not a finished run directory (or a bad --out).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tether_core.errors import InputError, TetherError

FORMATS = ("parquet", "mcap")
DEFAULT_NAMES = {"parquet": "trajectory.parquet", "mcap": "recording.mcap"}
EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="DIR", type=Path, help="a finished run directory")
    parser.add_argument("--format", "-f", choices=FORMATS, required=True,
                        help="parquet: trajectory (long form) and metrics for pandas/polars; "
                             "mcap: the run for Foxglove (SceneUpdate, PosesInFrame, metrics, "
                             "Log)")
    parser.add_argument("--out", "-o", type=Path, default=None, metavar="FILE",
                        help="the file to write (default DIR/trajectory.parquet, with "
                             "DIR/trajectory.metrics.parquet beside it; DIR/recording.mcap). "
                             "Parquet: the metrics go to STEM.metrics.parquet beside FILE")
    parser.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")


def main(args: argparse.Namespace) -> int:
    from tether_export.rundata import load_run

    run_dir: Path = args.run_dir
    out: Path = args.out or run_dir / DEFAULT_NAMES[args.format]
    if out.is_dir():
        print(f"tether export: --out {out} is a directory; name a file", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        run = load_run(run_dir)
        if args.format == "parquet":
            from tether_export.to_parquet import write_parquet

            written = write_parquet(run, out)
            lines = [f"{written[0]}: trajectory, {run.ticks} ticks x {len(run.agent_ids)} "
                     f"agents", f"{written[1]}: metrics, {run.ticks} ticks"]
        else:
            from tether_export.to_mcap import write_mcap

            path, count = write_mcap(run, out)
            lines = [f"{path}: {count} messages, {run.ticks} ticks (open it in Foxglove)"]
    except InputError as e:
        print(f"tether export: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (TetherError, OSError) as e:
        print(f"tether export: {e}", file=sys.stderr)
        return EXIT_FAILURE
    if not args.quiet:
        for line in lines:
            print(line)
    return EXIT_OK
