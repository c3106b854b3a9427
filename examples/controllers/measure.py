"""What metrics.json cannot say of a free task (it has no goal): how far the group came.

    python examples/controllers/measure.py RUN_DIR [RUN_DIR...]

For each run directory: the group's diameter (largest pairwise distance) at the start
and the end, and the first time from which it stays below 0.1 m and 0.01 m (rendezvous);
for leaders (the task's informed agents, whose controller has a params.goal), the final
distance to the goal and the first time within 0.1 m of it; and the generic metrics.
docs/controllers.md's tables were made with it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def settled(t: np.ndarray, value: np.ndarray, below: float) -> float | None:
    """The first time from which ``value`` stays below ``below``, or None."""
    above = np.flatnonzero(value >= below)
    if len(above) == 0:
        return float(t[0])
    return None if above[-1] == len(value) - 1 else float(t[above[-1] + 1])


def measure(run: Path) -> dict[str, object]:
    trajectory = np.load(run / "trajectory.npz")
    metrics = json.loads((run / "metrics.json").read_text())
    scenario = json.loads((run / "scenario.json").read_text())
    t, p = trajectory["t"], trajectory["pose"][:, :, :2]
    gaps = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=3)
    diameter = gaps.max(axis=(1, 2))
    out: dict[str, object] = {
        "run": str(run), "mode": metrics.get("mode"), "wire": metrics.get("wire"),
        "agent_processes": metrics.get("agent_processes"),
        "ticks_per_s": round(metrics["ticks_per_s"], 1),
        "fiedler_min": metrics["fiedler_min"],
        "connected_throughout": metrics["connected_throughout"],
        "edges_broken": metrics["edges_broken"],
        "min_pair_distance": metrics["min_pair_distance"],
        "diameter_start": float(diameter[0]), "diameter_end": float(diameter[-1]),
        "diameter_below_0.1_from": settled(t, diameter, 0.1),
        "diameter_below_0.01_from": settled(t, diameter, 0.01),
    }
    for key in ("final_error", "converged", "convergence_time"):
        if key in metrics:
            out[key] = metrics[key]
    goal = ((scenario["task"].get("controller") or {}).get("params") or {}).get("goal")
    ids = [str(a) for a in trajectory["agent_ids"]]
    for leader in scenario["task"].get("informed", []) if goal else []:
        d = np.linalg.norm(p[:, ids.index(leader)] - np.asarray(goal), axis=1)
        out[f"{leader}_to_goal_end"] = float(d[-1])
        out[f"{leader}_within_0.1_from"] = settled(t, d, 0.1)
        out["farthest_to_goal_end"] = float(np.linalg.norm(p[-1] - np.asarray(goal),
                                                           axis=1).max())
    return out


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        print(json.dumps(measure(Path(arg)), indent=2))
