"""`task.initial_graph`: the paper's assumption by default, a connected start on opt-in."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from test_placement import uf_doc
from test_scenario_schema import formation_doc
from tether_core.errors import ScenarioError
from tether_schemas import parse_scenario
from tether_schemas.checks import proximity_components


def _apart(doc: dict[str, Any]) -> dict[str, Any]:
    """The chain a0-a1-a2-a3 started in the order a0, a2, a1, a3, 1.9 m apart: a connected
    proximity graph (R_c = 2 m) without the desired edges a0-a1 and a2-a3 (3.8 m)."""
    for a, x in zip(doc["agents"], (0.0, 3.8, 1.9, 5.7), strict=True):
        a["start"] = [x - 3.0, 0.5]
    return doc


def test_default_refuses_a_start_without_the_desired_graph() -> None:
    doc = _apart(formation_doc())
    with pytest.raises(ScenarioError) as e:
        parse_scenario(doc)
    assert any(p.path.startswith("task.edges[") and "contains the desired graph" in p.message
               for p in e.value.problems)
    doc["task"]["initial_graph"] = "contains_desired"  # the default, spelt out
    with pytest.raises(ScenarioError):
        parse_scenario(doc)


def test_connected_accepts_it() -> None:
    doc = _apart(formation_doc())
    doc["task"]["initial_graph"] = "connected"
    s = parse_scenario(doc)
    assert s.task.kind == "formation" and s.task.initial_graph == "connected"


def test_connected_refuses_a_disconnected_start() -> None:
    doc = _apart(formation_doc())
    doc["task"]["initial_graph"] = "connected"
    doc["agents"][3]["start"] = [8.0, 0.5]  # 5.1 m from the others
    with pytest.raises(ScenarioError) as e:
        parse_scenario(doc)
    (p,) = e.value.problems
    assert p.path == "agents[3].start" and "connected initial proximity graph" in p.message


def test_unknown_value_is_refused() -> None:
    doc = formation_doc()
    doc["task"]["initial_graph"] = "anything"
    with pytest.raises(ScenarioError) as e:
        parse_scenario(doc)
    assert any(p.path == "task.initial_graph" for p in e.value.problems)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_connected_placement_gives_a_connected_graph(seed: int) -> None:
    doc = uf_doc(seed)
    doc["task"]["initial_graph"] = "connected"
    s = parse_scenario(doc)
    xy = s.starts_array()[:, :2]
    assert len(set(proximity_components(xy, s.world.sensing_radius).tolist())) == 1
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2)[np.triu_indices(len(xy), 1)]
    assert d.min() > s.task.collision_buffer
    # Not grown along the desired edges: some of them are out of range at the start.
    where = {a.id: xy[i] for i, a in enumerate(s.agents)}
    out = sum(math.dist(where[a], where[b]) >= s.world.sensing_radius for a, b in s.task.edges)
    if seed == 0:
        assert out > 0
    assert parse_scenario(doc).starts_array().tolist() == s.starts_array().tolist()


def test_default_placement_is_unchanged() -> None:
    plain = parse_scenario(uf_doc(4))
    doc = uf_doc(4)
    doc["task"]["initial_graph"] = "contains_desired"
    assert parse_scenario(doc).starts_array().tolist() == plain.starts_array().tolist()
