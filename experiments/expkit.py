"""Helpers shared by the per-placement experiments (informed.py, initial_graph.py)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy.sparse.csgraph import shortest_path

from tether_campaign.report import wilson

__all__ = ["ROOT", "adjacency", "argmax_lowest", "centralities", "runs", "wilson", "with_starts"]

ROOT = Path(__file__).resolve().parent.parent


def runs(out: Path, doc: str, measure: Callable[[int], list[dict[str, Any]]],
         ) -> list[dict[str, Any]]:
    """An experiment's rows: its runs.json if that holds the seeds asked for (and no
    --rerun), else ``measure(seeds)``, kept in runs.json. ``doc``: the script's --help."""
    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=100, help="placements (seeds 0..N-1)")
    ap.add_argument("--rerun", action="store_true",
                    help="run again even if runs.json has these seeds (default: reuse it)")
    args = ap.parse_args()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "runs.json"
    rows: list[dict[str, Any]] = json.loads(path.read_text()) if path.exists() else []
    if rows and not args.rerun and {r["seed"] for r in rows} == set(range(args.seeds)):
        print(f"reusing {path} ({args.seeds} seeds; --rerun to run again)")
        return rows
    rows = measure(args.seeds)
    path.write_text(json.dumps(rows))
    return rows


def adjacency(xy: np.ndarray, radius: float) -> np.ndarray:
    """0/1 adjacency of the proximity graph (pairs strictly closer than radius)."""
    d = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=2)
    a: np.ndarray = ((d < radius) & ~np.eye(len(xy), dtype=bool)).astype(np.float64)
    return a


def centralities(a: np.ndarray) -> dict[str, np.ndarray]:
    """Degree, closeness (hops; Wasserman-Faust for a disconnected graph) and eigenvector
    centrality (leading eigenvector of the adjacency, made non-negative)."""
    n = len(a)
    hops = shortest_path(a, method="D", unweighted=True, directed=False)
    closeness = np.zeros(n)
    for i in range(n):
        reach = np.isfinite(hops[i]) & (np.arange(n) != i)
        total = hops[i][reach].sum()
        r = int(reach.sum())
        closeness[i] = (r / total) * (r / (n - 1)) if total > 0 else 0.0
    _, vecs = np.linalg.eigh(a)
    lead = vecs[:, -1]
    eig = np.abs(lead) if lead.sum() >= 0 else np.abs(-lead)
    return {"degree": a.sum(axis=1), "closeness": closeness, "eigenvector": eig}


def argmax_lowest(v: np.ndarray) -> int:
    """Index of the largest value; ties (to 1e-9) go to the lowest index."""
    return int(np.flatnonzero(v >= v.max() - 1e-9)[0])


def with_starts(doc: dict[str, Any], starts: list[list[float]]) -> dict[str, Any]:
    """A copy of the scenario document with these starts (and its placement kept)."""
    import copy

    out = copy.deepcopy(doc)
    for agent, start in zip(out["agents"], starts, strict=True):
        agent["start"] = [float(v) for v in start]
    return out
