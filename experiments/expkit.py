"""Helpers shared by the per-placement experiments (informed.py, initial_graph.py)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from scipy.sparse.csgraph import shortest_path

ROOT = Path(__file__).resolve().parent.parent


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % Wilson score interval of k successes out of n."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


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
