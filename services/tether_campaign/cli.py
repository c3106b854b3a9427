"""`tether campaign FILE --out DIR` and `tether campaign report DIR`."""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tether_core.errors import InputError, TetherError

if TYPE_CHECKING:
    from rich.console import Console

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130

DESCRIPTION = """\
Run a campaign: a scenario over a grid of parameter values (dotted paths into the
scenario, e.g. task.gain, faults[0].probability, task.controller.params.gain) times
placement seeds, on Dask: an embedded LocalCluster of --workers processes by default,
or an existing Dask cluster (--scheduler; dask-jobqueue for Slurm, see README).

Every cell's scenario is checked before anything runs (exit 2 naming the cell's
values and the path; nothing run, nothing written). Results go to DIR/results.parquet
(one row per run: cell, seed, one column per grid path, every scalar of metrics.json,
success, status, error), DIR/summary.md and DIR/figures/. Finished runs are kept as
they finish (DIR/runs.jsonl): the same command after a crash, kill -9 or Ctrl-C runs
only the missing ones. `tether campaign report DIR` remakes summary.md and figures/
from the table."""

EPILOG = """\
campaign file (YAML):
  name: gain-dt
  scenario: uf_formation.yaml      # relative to the campaign file
  mode: inprocess                  # or distributed: each run a real tether run
  seeds: {first: 0, count: 20}     # as tether sweep: seed set, starts dropped,
                                   # the scenario's placement places the agents
  grid:                            # the cartesian product; last path fastest
    task.gain: [0.5, 1.0, 2.0]
    time.dt: [0.05, 0.1, 0.2]

exit codes: 0 every run ran (some may have failed: see status/error), 2 bad input,
1 other failures (a figure that could not be drawn among them: named on one line; the
table and summary.md are written all the same), 130 interrupted (rerun the same
command to finish)"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = DESCRIPTION
    parser.epilog = EPILOG
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("what", nargs="+", metavar="FILE | report DIR",
                        help="a campaign file to run, or `report DIR` to remake DIR's "
                             "summary.md and figures from its results.parquet")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="the campaign's directory (required to run; reuse it to resume)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="worker processes of the embedded LocalCluster (default: one per "
                            f"core, {os.cpu_count()} here), one thread each")
    where.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                       help="use an existing Dask cluster by its scheduler's address instead; "
                            "its workers need Tether installed (and a shared filesystem for "
                            "--keep-runs)")
    parser.add_argument("--keep-runs", action="store_true",
                        help="keep every run's directory under DIR/runs/ (default: the table "
                             "only)")
    parser.add_argument("--no-figures", action="store_true", help="summary.md only")
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="no progress bar, no summary; errors only")


def main(args: argparse.Namespace) -> int:
    from rich.console import Console

    err = Console(stderr=True, highlight=False, soft_wrap=True)
    what: list[str] = args.what
    if what[0] == "report" and len(what) == 2:
        return _report(Path(what[1]), args, err)
    if len(what) != 1:
        err.print("tether campaign: expected FILE or `report DIR`", markup=False)
        return EXIT_BAD_INPUT
    if args.out is None:
        err.print("tether campaign: --out DIR is required to run a campaign", markup=False)
        return EXIT_BAD_INPUT
    if args.workers is not None and args.workers < 1:
        err.print("--workers: expected at least 1", markup=False)
        return EXIT_BAD_INPUT
    try:
        return _campaign(Path(what[0]), args, err)
    except InputError as e:
        for line in e.lines():
            err.print(line, markup=False)
        return EXIT_BAD_INPUT
    except TetherError as e:
        err.print(str(e), markup=False)
        return EXIT_FAILURE


def _report(path: Path, args: argparse.Namespace, err: Console) -> int:
    from .report import write_report
    from .store import read_table

    try:
        rows, manifest = read_table(path)
    except (TetherError, OSError, ValueError) as e:
        err.print(str(e), markup=False)
        return EXIT_BAD_INPUT
    report = write_report(path, rows, manifest, figures=not args.no_figures)
    for f in report.written:
        if not args.quiet:
            err.print(f"wrote {f}", markup=False)
    return _figure_failures(report.failed, path, err)


def _figure_failures(failed: list[str], path: Path, err: Console) -> int:
    """One line per figure that could not be drawn (even with -q); EXIT_FAILURE if any."""
    for line in failed:
        err.print(line, markup=False)
    if not failed:
        return EXIT_OK
    err.print(f"the table and summary.md are complete; `tether campaign report {path}` "
              "draws the figures again", markup=False)
    return EXIT_FAILURE


def _campaign(file: Path, args: argparse.Namespace, err: Console) -> int:
    from tether_schemas.loading import read_document

    from .campaign import fingerprint, load_campaign
    from .grid import cells, check_cells
    from .runner import RunSpec
    from .store import Store

    campaign, scenario_path = load_campaign(file)
    base = read_document(scenario_path)
    all_cells = cells(campaign.grid)
    docs, problems = check_cells(base, all_cells, campaign.seeds.first, str(file))
    if problems:
        for line in problems:
            err.print(line, markup=False)
        err.print(f"{file}: nothing was run", markup=False)
        return EXIT_BAD_INPUT
    manifest: dict[str, Any] = {
        # As the user would type it here: a report made elsewhere names no local folder.
        "name": campaign.name, "scenario": os.path.normpath(os.path.relpath(scenario_path)),
        "mode": campaign.mode,
        "seeds": campaign.seeds.model_dump(), "grid": campaign.grid,
        "cells": [c.values for c in all_cells],
        "fingerprint": fingerprint(campaign, base),
    }
    out: Path = args.out.resolve()
    store = Store.open(out, manifest)
    keys = {(c.index, s) for c in all_cells for s in campaign.seeds.values()}
    todo = [RunSpec(cell=c.index, seed=s, mode=campaign.mode, source=f"{file} cell {c.index}",
                    keep=str(out / "runs" / f"cell{c.index:04d}-seed{s:06d}")
                    if args.keep_runs else None)
            for c in all_cells for s in campaign.seeds.values() if not store.done(c.index, s)]
    total, already = len(keys), len(keys) - len(todo)
    def say(text: str) -> None:
        if not args.quiet:
            err.print(text, markup=False)

    say(f"campaign {campaign.name}: {len(all_cells)} cells x {campaign.seeds.count} seeds = "
        f"{total} runs ({campaign.mode})" + (f"; {already} done already" if already else ""))
    status = EXIT_OK
    try:
        if todo:
            status = _run(campaign.name, todo, docs, store, args, err, total, already, say)
    finally:
        table = store.write_table(keys)
        store.close()
    from .report import write_report
    from .store import read_table

    rows, _ = read_table(out)
    report = write_report(out, rows, manifest, figures=not args.no_figures)
    ok = sum(bool(r["success"]) for r in rows)
    bad = sum(r["status"] in ("error", "lost") for r in rows)
    say(f"{len(rows)}/{total} runs in {table}: {ok} succeeded, {bad} failed to run; "
        f"summary: {out / 'summary.md'}")
    drawn = _figure_failures(report.failed, out, err)
    return status if status != EXIT_OK else drawn


def _run(name: str, todo: list[Any], docs: list[dict[str, Any]], store: Any,
         args: argparse.Namespace, err: Console, total: int, already: int, say: Any) -> int:
    from .runner import execute

    with _client(args, say) as client, _progress(err, args, total, already) as advance:
        needed = {s.cell for s in todo}
        rows = execute(client, name, todo, {i: d for i, d in enumerate(docs) if i in needed})
        try:
            for row in rows:
                if row["status"] == "interrupted":  # a worker's Ctrl-C: not a result
                    continue
                store.add(row)
                advance(row["status"] in ("error", "lost"))
        except KeyboardInterrupt:
            rows.close()  # cancels what has not run
            say(f"interrupted: {len(store.rows)}/{total} runs kept; the same command "
                "runs the rest")
            return EXIT_INTERRUPTED
    return EXIT_OK


@contextlib.contextmanager
def _client(args: argparse.Namespace, say: Any) -> Iterator[Any]:
    from distributed import Client, LocalCluster

    if args.scheduler:
        with Client(args.scheduler, timeout=30) as client:
            n = len(client.scheduler_info(n_workers=-1)["workers"])
            say(f"Dask cluster {args.scheduler}: {n} worker{'s' if n != 1 else ''}")
            yield client
        return
    n = args.workers or os.cpu_count() or 1
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client:
        say(f"Dask LocalCluster: {n} worker{'s' if n != 1 else ''}")
        yield client


def _rate_column() -> Any:
    """A rich column: runs per second."""
    from rich.progress import ProgressColumn
    from rich.text import Text

    class Rate(ProgressColumn):
        def render(self, task: Any) -> Text:
            speed = task.finished_speed or task.speed
            return Text("– runs/s" if speed is None else f"{speed:.1f} runs/s")

    return Rate()


@contextlib.contextmanager
def _progress(err: Console, args: argparse.Namespace, total: int,
              already: int) -> Iterator[Any]:
    failures = [0]
    if args.quiet or not err.is_terminal:
        def count(failed: bool) -> None:
            failures[0] += failed

        yield count
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = (TextColumn("campaign"), BarColumn(), MofNCompleteColumn(), _rate_column(),
               TextColumn("ETA"), TimeRemainingColumn(), TimeElapsedColumn(),
               TextColumn("failures: {task.fields[failures]}"))
    with Progress(*columns, console=err, transient=False) as progress:
        task = progress.add_task("runs", total=total, completed=already, failures=0)

        def advance(failed: bool) -> None:
            failures[0] += failed
            progress.update(task, advance=1, failures=failures[0])

        yield advance
