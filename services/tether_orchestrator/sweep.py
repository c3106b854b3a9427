"""`tether sweep`: one scenario from many random starts, and how often it succeeds.

Each seed drops every given start and lets the scenario's ``placement`` place
the agents (DESIGN.md's feasibility rules), then runs in process. A run
succeeds when the graph stayed connected, no agent touched another agent, an
obstacle or the boundary, and the task converged.

A sweep is the smallest campaign (``tether campaign`` with an empty grid): the
campaign imports ``seeded_variant`` and ``succeeded`` from here, so both seed and
judge runs alike. The sweep stays a sequential loop in this process rather than a
call into the campaign: it lives in the orchestrator, a layer below
``tether_campaign``, and needs no Dask cluster for a few seeds.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from tether_core.errors import ScenarioError, TetherError
from tether_orchestrator.inprocess import run_inprocess

EXIT_BAD_INPUT = 2


def seeded_variant(data: dict[str, Any], seed: int) -> dict[str, Any]:
    """The scenario document with ``seed`` and every start left to placement."""
    if not isinstance(data.get("placement"), dict):
        raise ScenarioError(
            "placement: a sweep places the agents at random, so the scenario needs a "
            "placement section, e.g. placement: {kind: random, center: [0, 0], radius: 3.0}"
        )
    out = copy.deepcopy(data)
    out["seed"] = seed
    for agent in out.get("agents", []):
        if isinstance(agent, dict):
            agent.pop("start", None)
    return out


def succeeded(metrics: dict[str, Any]) -> bool:
    """Connected throughout, nothing touched, converged (a free task has no goal: the first
    two)."""
    clear = all(
        metrics[key] is None or metrics[key] > 0.0
        for key in ("min_obstacle_distance", "min_boundary_distance")
    )
    kind_ok = metrics.get("final_heading_error") is not None or (
        metrics["min_pair_distance"] is None or metrics["min_pair_distance"] > 0.0
    )
    converged = metrics.get("converged", True)
    return bool(metrics["connected_throughout"] and clear and kind_ok and converged)


def sweep(data: dict[str, Any], seeds: Iterable[int], source: str = "") -> Iterator[dict[str, Any]]:
    """Run every seed; yield one row per seed (seed, success, the metrics that matter)."""
    from tether_schemas.loading import parse_scenario

    for seed in seeds:
        scenario = parse_scenario(seeded_variant(data, seed), source)
        _, outcome = run_inprocess(scenario)
        m = outcome.metrics
        row = {
            "seed": seed,
            "success": succeeded(m),
            "connected_throughout": m["connected_throughout"],
            "converged": m.get("converged"),
            "final_error": m.get("final_error"),
            "fiedler_min": m["fiedler_min"],
            "min_pair_distance": m["min_pair_distance"],
            "min_obstacle_distance": m["min_obstacle_distance"],
            "convergence_time": m.get("convergence_time"),
        }
        if "final_heading_errors" in m:
            row["final_heading_error"] = m["final_heading_error"]
            row["final_heading_errors"] = m["final_heading_errors"]
        yield row


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario file with a placement section")
    parser.add_argument("--seeds", type=int, default=20, help="how many seeds (default 20)")
    parser.add_argument("--first-seed", type=int, default=0, help="first seed (default 0)")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows as JSON")


def main(args: argparse.Namespace) -> int:
    from tether_schemas.loading import read_document

    if args.seeds < 1:
        print("--seeds: expected at least 1 seed", file=sys.stderr)
        return EXIT_BAD_INPUT
    rows = []
    try:
        data = read_document(args.scenario)
        seeds = range(args.first_seed, args.first_seed + args.seeds)
        for row in sweep(data, seeds, str(args.scenario)):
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
    parts = [
        f"seed {row['seed']:4d}",
        "ok  " if row["success"] else "FAIL",
        f"final error {row['final_error']:.3g}",
        f"fiedler min {row['fiedler_min']:.3g}" if row["fiedler_min"] is not None else "",
        f"converged at {row['convergence_time']:.1f} s" if row["convergence_time"] is not None
        else "not converged",
    ]
    if "final_heading_error" in row:
        parts.append(f"heading error {row['final_heading_error']:.3f} rad")
    return "  ".join(p for p in parts if p)
