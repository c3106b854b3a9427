"""One run of a campaign, and the runs on Dask.

``run_one`` is what a Dask worker executes: the cell's document with the seed
placed (``tether sweep``'s ``seeded_variant``), parsed, run in process (or as a real
``tether run`` in distributed mode), and reduced to a row. A run that raises is a
row with status ``error`` and the error; it never raises itself.

``execute`` submits every missing run to a Dask client and hands back rows as
they complete (``distributed.as_completed``). Scheduling, worker processes and
re-running the tasks of a worker that died are Dask's: a LocalCluster's nannies
restart dead workers, and the scheduler reschedules their tasks (up to
``distributed.scheduler.allowed-failures`` times, then ``KilledWorker``). A task
that Dask itself could not complete (KilledWorker, a worker without Tether) is a
row with status ``lost``: recorded, and run again by the next invocation.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import traceback
import uuid
from collections.abc import Generator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from distributed import Client

SCALARS = (bool, int, float, str)
# metrics.json keys that are not results: wall times and the random run id differ between
# two runs of one scenario.
WALL_KEYS = ("wall_time_s", "ticks_per_s", "startup_s", "run_id")
DISTRIBUTED_TIMEOUT_S = 600.0


@dataclass(frozen=True)
class RunSpec:
    cell: int
    seed: int
    mode: str = "inprocess"
    keep: str | None = None  # a directory for this run's files (--keep-runs)
    source: str = ""
    # metrics.json keys kept whatever their type (a campaign's table keeps scalars only;
    # tether sweep keeps final_heading_errors, a list)
    lists: tuple[str, ...] = ()


def run_one(spec: RunSpec, doc: dict[str, Any]) -> dict[str, Any]:
    """The row of one run: cell, seed, the scalars of metrics.json, success, status,
    error."""
    row: dict[str, Any] = {"cell": spec.cell, "seed": spec.seed}
    try:
        if spec.mode == "distributed":
            metrics = _run_distributed(spec, doc)
        else:
            metrics = _run_inprocess(spec, doc)
    except Exception as exc:  # a failing run is a result: recorded, the campaign goes on
        row.update(metrics={}, success=False, status="error", error=_describe(exc))
        return row
    from tether_orchestrator.sweep import succeeded

    scalars = {k: v for k, v in metrics.items()
               if k not in ("seed", "status")
               and (v is None or isinstance(v, SCALARS) or k in spec.lists)}
    try:
        ok = succeeded(metrics)
    except (KeyError, TypeError):
        ok = False
    row.update(metrics=scalars, success=ok, status=str(metrics.get("status", "")), error="")
    if metrics.get("status") not in (None, "completed"):
        row["error"] = str(metrics.get("stop_reason") or "")
    return row


def _run_inprocess(spec: RunSpec, doc: dict[str, Any]) -> dict[str, Any]:
    from tether_agent.registry import choices
    from tether_orchestrator.inprocess import run_inprocess
    from tether_orchestrator.sweep import seeded_variant
    from tether_schemas.loading import parse_scenario
    from tether_world.rundir import RunDirectory

    scenario = parse_scenario(seeded_variant(doc, spec.seed), spec.source)
    choices(scenario, spec.source)
    run = RunDirectory.create(Path(spec.keep), force=True) if spec.keep else None
    _, outcome = run_inprocess(scenario, run)
    return dict(outcome.metrics)


def _run_distributed(spec: RunSpec, doc: dict[str, Any]) -> dict[str, Any]:
    """A real `tether run` (world and agent processes on Zenoh) of the seeded document."""
    from tether_orchestrator.sweep import seeded_variant

    tmp = Path(tempfile.mkdtemp(prefix="tether-campaign-"))
    try:
        scenario_file = tmp / "scenario.json"
        scenario_file.write_text(json.dumps(seeded_variant(doc, spec.seed)), encoding="utf-8")
        out = Path(spec.keep) if spec.keep else tmp / "run"
        cmd = [sys.executable, "-m", "tether_cli.main", "run", str(scenario_file), "--out",
               str(out), "--force", "-q", "--no-recorder"]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=DISTRIBUTED_TIMEOUT_S,
                              env=os.environ | {"PYTHONUNBUFFERED": "1"}, check=False)
        metrics_file = out / "metrics.json"
        if not metrics_file.exists():
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
            raise RuntimeError(f"tether run exited {proc.returncode} without metrics.json: "
                               + " | ".join(tail))
        metrics: dict[str, Any] = json.loads(metrics_file.read_text(encoding="utf-8"))
        return metrics
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _describe(exc: BaseException) -> str:
    from tether_core.errors import InputError

    if isinstance(exc, InputError):
        return f"{type(exc).__name__}: " + "; ".join(str(p) for p in exc.problems)
    last = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    where = f" (at {Path(last[0].filename).name}:{last[0].lineno})" if last else ""
    return f"{type(exc).__name__}: {exc}{where}"


def _document(doc: dict[str, Any]) -> dict[str, Any]:
    """A cell's document, as the result of a task (see ``execute``)."""
    return doc


def execute(client: Client, name: str, specs: list[RunSpec],
            docs: dict[int, dict[str, Any]]) -> Generator[dict[str, Any], None, None]:
    """Submit every run in ``specs`` and yield its row as it completes (any order).
    Closing the generator (Ctrl-C) cancels what has not run."""
    from distributed import as_completed

    token = uuid.uuid4().hex[:8]  # keys unique on a shared cluster
    # One copy of each cell's document on the cluster, as a task's result rather than
    # scattered data: a scattered value that dies with its worker can never be made again,
    # and every run needing it would be lost; a task's result is recomputed, and the runs
    # of a dead worker are rescheduled as the README says.
    cell_docs = {c: client.submit(_document, doc, pure=False, key=f"tether-{name}-{token}-d{c}")
                 for c, doc in docs.items()}
    futures = [client.submit(run_one, spec, cell_docs[spec.cell], pure=False,
                             key=f"tether-{name}-{token}-c{spec.cell}-s{spec.seed}")
               for spec in specs]
    by_key = dict(zip((f.key for f in futures), specs, strict=True))
    try:
        for fut in as_completed(futures):
            spec = by_key[fut.key]
            if fut.status == "finished":
                row: dict[str, Any] = fut.result()
            else:  # Dask gave up on it (KilledWorker, ...) or it was cancelled
                try:
                    exc = fut.exception()
                    what = (f"{type(exc).__name__}: {exc}" if exc is not None else
                            f"Dask gave the run up ({fut.status}) without an error")
                except Exception as e:
                    what = f"{type(e).__name__}: {e}"
                row = {"cell": spec.cell, "seed": spec.seed, "metrics": {}, "success": False,
                       "status": "lost", "error": what}
            fut.release()
            yield row
    finally:
        client.cancel([f for f in futures if not f.done()])
        client.cancel(list(cell_docs.values()))
