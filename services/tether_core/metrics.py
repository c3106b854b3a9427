"""Run metrics from the true state: connectivity, distances, errors (pure numpy/scipy).

Per tick: the Fiedler value lambda_2 of the proximity graph's Laplacian
(d <= R_s, the same pairs the sensor sees) and whether the graph is connected
(both in tether_core.graph), the minimum pair, obstacle and boundary distances,
the task error (formation: sum over desired edges of |q_i - q_j - c_ij|^2;
rendezvous: max |p_i - p*|) and, for rendezvous, the largest heading error
|theta_i - theta*|.
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from tether_core.geometry import FloatArray, norms, wrap_angles
from tether_core.sensing import DENSE_MAX, upper_pairs


def min_pair_distance(positions: FloatArray) -> float:
    """Smallest distance between two agents (inf for a single agent)."""
    n = len(positions)
    if n < 2:
        return float("inf")
    if n <= DENSE_MAX:
        i, j = upper_pairs(n)
        return float(norms(positions[j] - positions[i]).min())
    d, _ = cKDTree(positions).query(positions, k=2)
    return float(d[:, 1].min())


def min_obstacle_distance(positions: FloatArray, obstacles: FloatArray,
                          close: tuple[np.ndarray, np.ndarray] | None = None) -> float:
    """Smallest agent-obstacle distance (inf without obstacles).

    ``close``: (agent, obstacle) pairs known to hold every pair within some radius
    (the sensor's); if there is any, the nearest pair is among them.
    """
    if len(obstacles) == 0:
        return float("inf")
    if close is not None and len(close[0]):
        agent, k = close
        return float(norms(obstacles[k] - positions[agent]).min())
    if len(positions) * len(obstacles) <= DENSE_MAX * 64:
        rel = obstacles[None, :, :] - positions[:, None, :]
        return float(np.sqrt(rel[..., 0] ** 2 + rel[..., 1] ** 2).min())
    d, _ = cKDTree(obstacles).query(positions, k=1)
    return float(np.min(d))


@dataclass(frozen=True)
class TaskError:
    """How far a state is from the task's goal; built once per run from the scenario."""

    kind: str
    edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.intp))
    offsets: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))  # c_ij per edge
    goal: FloatArray = field(default_factory=lambda: np.zeros(2))
    goal_heading: float = 0.0

    def error(self, pose: FloatArray) -> float:
        """Formation: sum of squared edge errors; rendezvous: max distance to the goal;
        free (no goal): NaN."""
        if self.kind == "free":
            return float("nan")
        if self.kind == "formation":
            e = pose[self.edges[:, 0], :2] - pose[self.edges[:, 1], :2] - self.offsets
            return float((e * e).sum())
        return float(norms(pose[:, :2] - self.goal).max())

    def heading_errors(self, pose: FloatArray) -> FloatArray:
        """Per agent wrap(theta_i - theta*) (rendezvous); zeros for the others."""
        if self.kind != "rendezvous":
            return np.zeros(len(pose))
        return wrap_angles(pose[:, 2] - self.goal_heading)


SERIES = (
    "fiedler",
    "connected",
    "min_pair_distance",
    "min_obstacle_distance",
    "min_boundary_distance",
    "error",
    "heading_error",
    "edges_broken",
    "messages_sent",  # neighbour messages sent with the commands that led to this state
    "messages_delivered",  # ... that reached an agent's reading of this state
    "messages_dropped",  # ... lost on the way (tether_world.network's causes)
)


@dataclass
class MetricSeries:
    """The per-tick metrics of a run, appended as the world steps."""

    # Packed doubles (8 bytes a value, not a Python float each): a long run's series
    # stay small in the world's memory.
    rows: dict[str, array[float]] = field(default_factory=lambda: {k: array("d") for k in SERIES})

    def append(self, **values: float) -> None:
        for key in SERIES:
            self.rows[key].append(values[key])

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.array(v, dtype=np.float64) for k, v in self.rows.items()}


def convergence_time(t: FloatArray, error: FloatArray, tolerance: float) -> float | None:
    """The first time from which the error stays below ``tolerance`` to the end, or None."""
    above = np.flatnonzero(error >= tolerance)
    if len(above) == 0:
        return float(t[0])
    if above[-1] == len(error) - 1:
        return None
    return float(t[above[-1] + 1])


def _finite(x: float) -> float | None:
    """JSON has no inf or NaN: report them as null."""
    return float(x) if np.isfinite(x) else None


def summarize(
    t: FloatArray,
    series: dict[str, np.ndarray],
    final_heading_errors: FloatArray,
    tolerance: float,
    kind: str,
) -> dict[str, object]:
    """metrics.json's quantities (DESIGN.md) from the series of a run."""
    fiedler = series["fiedler"]
    final_error = float(series["error"][-1])
    out: dict[str, object] = {
        "ticks": len(t) - 1,
        "sim_time": float(t[-1]),
        "fiedler_min": _finite(float(np.nanmin(fiedler))) if np.any(np.isfinite(fiedler)) else None,
        "connected_throughout": bool(np.all(series["connected"] > 0)),
        "edges_broken": int(series["edges_broken"][-1]),
        "min_pair_distance": _finite(float(series["min_pair_distance"].min())),
        "min_obstacle_distance": _finite(float(series["min_obstacle_distance"].min())),
        "min_boundary_distance": float(series["min_boundary_distance"].min()),
    }
    if kind != "free":  # a free task has no goal: no error or convergence to invent
        out.update(final_error=final_error, tolerance=tolerance,
                   converged=final_error < tolerance,
                   convergence_time=convergence_time(t, series["error"], tolerance))
    if kind == "rendezvous":
        out["final_heading_error"] = float(np.abs(final_heading_errors).max())
        out["final_heading_errors"] = [float(x) for x in final_heading_errors]
    return out
