"""`tether finish DIR`: write the run directory of a run whose world or orchestrator died,
from its tick log (every state up to the crash) and its scenario.json."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from tether_core.errors import RunDirectoryError, TetherError
from tether_core.metrics import summarize
from tether_world.rundir import RunDirectory
from tether_world.simulation import task_error_for, tolerance_of
from tether_world.ticklog import LOG_NAME, read_log


def finish_from_log(path: Path, reason: str) -> dict[str, Any]:
    """trajectory.npz, metrics.npz, metrics.json and a closing event, from DIR/ticks.log."""
    from tether_schemas.loading import load_scenario

    log_path = path / LOG_NAME
    if not log_path.exists():
        raise RunDirectoryError(
            f"{path}: no {LOG_NAME}: the run finished normally, or never started.")
    scenario = load_scenario(path / "scenario.json")
    log = read_log(log_path)
    if len(log.t) == 0:
        raise RunDirectoryError(f"{path}: the tick log holds no complete state.")
    heading = task_error_for(scenario).heading_errors(log.pose[-1])
    metrics = summarize(log.t, log.series, heading, tolerance_of(scenario),
                        scenario.task.kind)
    ticks = len(log.t) - 1
    metrics.update(status="crashed", stop_reason=reason, scenario=scenario.name,
                   seed=scenario.seed, agents=len(scenario.agents), recovered_from=LOG_NAME)
    run = RunDirectory.open(path)
    run.event({"tick": ticks, "kind": "run_stop", "status": "crashed", "reason": reason})
    run.write_arrays(log.trajectory(), log.series | {"t": log.t})
    run.write_metrics(metrics)
    run.close()
    (path / LOG_NAME).unlink(missing_ok=True)
    return metrics


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", type=Path, help="the run directory of a crashed run")
    parser.add_argument("--reason", default="finished from the tick log after a crash",
                        help="why the run stopped, for metrics.json and events.jsonl")


def main(args: argparse.Namespace) -> int:
    try:
        metrics = finish_from_log(args.run_dir, args.reason)
    except TetherError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    except (OSError, ValueError) as exc:
        print(f"{args.run_dir}: cannot read the tick log: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({k: metrics[k] for k in ("status", "ticks", "sim_time")}))
    print(f"Run directory finished from its tick log: {args.run_dir}")
    return 0
