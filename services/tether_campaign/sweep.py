"""`tether sweep`: one scenario from many random starts, and how often it succeeds.

A sweep is the smallest campaign: one cell (an empty grid) times placement seeds.
It is checked like a campaign's cells (``grid.check_cells``: the first seed placed,
validated, every controller found; a problem exits 2, nothing run) and every seed
is a ``runner.RunSpec`` run by ``runner.run_one``, the function a campaign's Dask
workers run: the same seeding (``seeded_variant``: the seed set, the starts dropped,
the scenario's ``placement`` places the agents), the same success rule
(``succeeded``: connected throughout, nothing touched, converged) and the same rows.

With ``--workers 1`` (the default) the runs go one after another in this process,
with no Dask cluster to start; with ``--workers N`` they go to a LocalCluster of N
processes through ``runner.execute``, and are printed in seed order. A sweep keeps
no journal and no table (``tether campaign`` does).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from tether_core.errors import ScenarioError, TetherError
from tether_orchestrator.sweep import seeded_variant, succeeded

from .grid import cells, check_cells
from .runner import RunSpec, run_one

EXIT_BAD_INPUT = 2
__all__ = ["add_arguments", "main", "seeded_variant", "succeeded", "sweep"]

# The metrics of a sweep's row, in this order; the heading ones only for unicycles.
ROW_KEYS = ("connected_throughout", "converged", "final_error", "fiedler_min",
            "min_pair_distance", "min_obstacle_distance", "convergence_time")
HEADING_KEYS = ("final_heading_error", "final_heading_errors")


def sweep(data: dict[str, Any], seeds: Iterable[int], source: str = "",
          workers: int = 1) -> Iterator[dict[str, Any]]:
    """Run every seed of the one-cell campaign ``data``; yield one row per seed, in seed
    order (seed, success, the metrics that matter; ``error`` if the run raised).
    ScenarioError before anything runs if the scenario is not valid."""
    seeds = list(seeds)
    if not seeds:
        return
    (cell,) = cells({})
    docs, problems = check_cells(data, [cell], seeds[0], source or "scenario")
    if problems:
        raise ScenarioError("\n".join(problems))
    specs = [RunSpec(cell=cell.index, seed=s, source=source, lists=HEADING_KEYS)
             for s in seeds]
    if workers <= 1:
        for spec in specs:
            yield _row(run_one(spec, docs[0]))
        return
    yield from _on_dask(specs, docs[0], workers)


def _on_dask(specs: list[RunSpec], doc: dict[str, Any],
             workers: int) -> Iterator[dict[str, Any]]:
    """The runs on a LocalCluster, yielded in the order of ``specs``."""
    from distributed import Client, LocalCluster

    from .runner import execute

    order = {s.seed: i for i, s in enumerate(specs)}
    waiting: dict[int, dict[str, Any]] = {}
    nxt = 0
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client:
        rows = execute(client, "sweep", specs, {0: doc})
        try:
            for row in rows:
                waiting[order[row["seed"]]] = row
                while nxt in waiting:
                    yield _row(waiting.pop(nxt))
                    nxt += 1
        finally:
            rows.close()


def _row(run: dict[str, Any]) -> dict[str, Any]:
    """A campaign row (runner.run_one) as a sweep's row."""
    m = run["metrics"]
    row: dict[str, Any] = {"seed": run["seed"], "success": run["success"]}
    row.update({k: m.get(k) for k in ROW_KEYS})
    if "final_heading_errors" in m:
        row.update({k: m[k] for k in HEADING_KEYS})
    if run["status"] in ("error", "lost"):
        row["error"] = run["error"]
    return row


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Run a scenario from many random placements and print its success rate: a "
        "campaign of one cell (tether campaign with no grid), checked and run by the "
        "campaign's runner.")
    parser.add_argument("scenario", type=Path, help="scenario file with a placement section")
    parser.add_argument("--seeds", type=int, default=20, help="how many seeds (default 20)")
    parser.add_argument("--first-seed", type=int, default=0, help="first seed (default 0)")
    parser.add_argument("--workers", type=int, default=1, metavar="N",
                        help="1 (default): one run after another in this process, no Dask; "
                             "N > 1: a Dask LocalCluster of N worker processes")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows as JSON")


def main(args: argparse.Namespace) -> int:
    from tether_schemas.loading import read_document

    if args.seeds < 1:
        print("--seeds: expected at least 1 seed", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.workers < 1:
        print("--workers: expected at least 1", file=sys.stderr)
        return EXIT_BAD_INPUT
    rows = []
    try:
        data = read_document(args.scenario)
        seeds = range(args.first_seed, args.first_seed + args.seeds)
        for row in sweep(data, seeds, str(args.scenario), workers=args.workers):
            rows.append(row)
            print(_line(row), flush=True)
    except TetherError as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_BAD_INPUT
    wins = sum(r["success"] for r in rows)
    print(f"success: {wins}/{len(rows)} ({100.0 * wins / len(rows):.0f}%)")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
    return 0


def _line(row: dict[str, Any]) -> str:
    if "error" in row:
        return f"seed {row['seed']:4d}  ERROR {row['error']}"
    parts = [
        f"seed {row['seed']:4d}",
        "ok  " if row["success"] else "FAIL",
        f"final error {row['final_error']:.3g}" if row["final_error"] is not None else "",
        f"fiedler min {row['fiedler_min']:.3g}" if row["fiedler_min"] is not None else "",
        f"converged at {row['convergence_time']:.1f} s" if row["convergence_time"] is not None
        else "not converged",
    ]
    if "final_heading_error" in row:
        parts.append(f"heading error {row['final_heading_error']:.3f} rad")
    return "  ".join(p for p in parts if p)
