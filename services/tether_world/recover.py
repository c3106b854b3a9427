"""`tether finish DIR`: write the run directory of a run whose world and orchestrator both
died, from its tick log (every state up to the crash) and its scenario.json.

It is needed only then: after Ctrl-C, a SIGTERM, or a kill -9 of either one alone, the
one left (the world, or the orchestrator from the world's tick log) finishes the run
directory itself, and ``tether finish`` says it is complete already."""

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
        if not (path / "scenario.json").exists():
            raise RunDirectoryError(f"{path}: no scenario.json: not a run directory.")
        raise RunDirectoryError(f"{path}: no {LOG_NAME} and no trajectory.npz: the run never "
                                "started (or its tick log was removed).")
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
    parser.description = (
        "Write the run directory of a crashed run from its tick log (ticks.log): needed only "
        "when the world and the orchestrator (tether run) both died, e.g. a kill -9 of both or "
        "a power cut; after Ctrl-C, a SIGTERM or a kill -9 of only one of them the run "
        "directory is complete already, and this says so.")
    parser.epilog = ("exit codes: 0 finished, or complete already; 2 not a run directory, or "
                     "one with no tick log to finish from")
    parser.add_argument("run_dir", type=Path, help="the run directory of a crashed run")
    parser.add_argument("--reason", default="finished from the tick log after a crash",
                        help="why the run stopped, for metrics.json and events.jsonl")


def complete(path: Path) -> bool:
    """Whether ``path`` holds a finished run already (its arrays, and no tick log)."""
    return (not (path / LOG_NAME).exists()
            and all((path / name).exists() for name in ("trajectory.npz", "metrics.json")))


def main(args: argparse.Namespace) -> int:
    if complete(args.run_dir):
        status = json.loads((args.run_dir / "metrics.json").read_text()).get("status")
        print(f"{args.run_dir} is complete already (status {status}): nothing to finish. "
              "`tether finish` is needed only when the world and the orchestrator both died.")
        return 0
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
