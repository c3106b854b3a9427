"""`tether world`: run the world service of one run (normally started by `tether run`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from tether_bus.config import ZenohOptions, add_zenoh_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run", required=True, help="run id: every key starts with tether/RUN/")
    parser.add_argument("--scenario", type=Path, required=True,
                        help="the resolved scenario (the run directory's scenario.json)")
    parser.add_argument("--out", type=Path, required=True, help="the run directory to write")
    parser.add_argument("--start-timeout", type=float, default=600.0,
                        help="seconds to wait for the orchestrator's start (default 600)")
    parser.add_argument("--agents-per-host", type=int, default=0, metavar="K",
                        help="the per-host wire mode: one reading message per host of K "
                             "consecutive agents (hosts h0, h1, ...) instead of one per agent")
    parser.add_argument("--paused", action="store_true",
                        help="hold the clock at tick 0 (its state and readings published) "
                             "until `tether ctl RUN resume` or `step N`")
    add_zenoh_arguments(parser)


def main(args: argparse.Namespace) -> int:
    from tether_bus.process import service_setup
    from tether_schemas.loading import load_scenario
    from tether_world.service import serve

    service_setup()
    scenario = load_scenario(args.scenario)
    outcome = serve(scenario, args.run, args.out, ZenohOptions.from_args(args),
                    start_timeout=args.start_timeout, per_host=args.agents_per_host,
                    paused=args.paused)
    print(f"world: {outcome.status} after {outcome.metrics['ticks']} ticks", flush=True)
    return 0 if outcome.status == "completed" else 1
