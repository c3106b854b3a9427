"""How a run from a random start is made and judged: ``seeded_variant`` and ``succeeded``.

Each seed drops every given start and lets the scenario's ``placement`` place
the agents (DESIGN.md's feasibility rules). A run succeeds when the graph stayed
connected, no agent touched another agent, an obstacle or the boundary, and the
task converged.

The command, ``tether sweep``, is a one-cell campaign and lives in
``tether_campaign.sweep`` (a layer above this one); the campaign's runner, its
cells' check and ``tether sweep`` all seed and judge runs with these two.
"""

from __future__ import annotations

import copy
from typing import Any

from tether_core.errors import ScenarioError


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
