"""Seeded random placement: determinism, every feasibility rule, and clear failures."""

from __future__ import annotations

import itertools
import math
import random
import time
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components
from scipy.spatial.distance import cdist, pdist, squareform

from test_scenario_schema import formation_doc, rendezvous_doc
from tether_core.errors import PlacementError
from tether_schemas import FormationTask, RendezvousTask, Scenario, parse_scenario, resolve_starts

# The letters "UF" on a 0.8 m grid, as in scenarios/uf_formation.yaml.
UF = {
    "u0": (0.0, 0.0), "u1": (0.8, 0.0), "u2": (1.6, 0.0), "u3": (0.0, 0.8), "u4": (0.0, 1.6),
    "u5": (0.0, 2.4), "u6": (0.0, 3.2), "u7": (1.6, 0.8), "u8": (1.6, 1.6), "u9": (1.6, 2.4),
    "u10": (1.6, 3.2), "f0": (2.8, 0.0), "f1": (2.8, 0.8), "f2": (2.8, 1.6), "f3": (2.8, 2.4),
    "f4": (2.8, 3.2), "f5": (3.6, 3.2), "f6": (4.4, 3.2), "f7": (3.6, 1.6), "f8": (4.4, 1.6),
}


def uf_doc(seed: int = 0) -> dict[str, Any]:
    """20 agents, no starts; desired edges join shape points closer than 1.25 m (with cycles)."""
    edges = [[a, b] for a, b in itertools.combinations(UF, 2) if math.dist(UF[a], UF[b]) < 1.25]
    return {
        "name": "uf", "seed": seed, "time": {"dt": 0.1, "duration": 50.0},
        "world": {"workspace_radius": 10.0, "sensing_radius": 2.0,
                  "obstacles": [[-1.0, 0.5], [1.0, -1.5], [0.0, 2.5], [2.5, 0.8], [-2.5, 2.0]]},
        "task": {"kind": "formation", "shape": {k: list(v) for k, v in UF.items()},
                 "edges": edges},
        "agents": [{"id": a, "dynamics": "single_integrator"} for a in UF],
        "placement": {"kind": "random", "center": [-1.0, -0.5], "radius": 3.5},
    }


def grid_doc(k: int, radius: float = 35.0) -> dict[str, Any]:
    """A k x k grid shape, 1 m apart: many cycles, so placement must switch to guidance."""
    ids = {(i, j): f"g{i}_{j}" for i in range(k) for j in range(k)}
    edges = [[ids[i, j], ids[i + di, j + dj]] for (i, j) in ids for di, dj in ((1, 0), (0, 1))
             if (i + di, j + dj) in ids]
    return {
        "name": "grid", "seed": 5, "time": {"dt": 0.1, "duration": 1.0},
        "world": {"workspace_radius": 40.0, "sensing_radius": 2.0},
        "task": {"kind": "formation", "shape": {v: [i, j] for (i, j), v in ids.items()},
                 "edges": edges},
        "agents": [{"id": v, "dynamics": "single_integrator"} for v in ids.values()],
        "placement": {"kind": "random", "radius": radius},
    }


def assert_clear(s: Scenario, placed: list[int]) -> np.ndarray:
    """Rules common to both tasks; returns the (N, 2) positions."""
    xy = s.starts_array()[:, :2]
    d1, pl = s.task.collision_buffer, s.placement
    assert pl is not None
    assert pdist(xy).min() > d1, "two agents within collision_buffer"
    if s.world.obstacles:
        assert cdist(xy, np.array(s.world.obstacles)).min() > d1, "an agent on an obstacle"
    p = xy[placed]
    assert np.all(s.world.workspace_radius - np.linalg.norm(p, axis=1) > d1), "near the boundary"
    assert np.all(np.linalg.norm(p - np.array(pl.center), axis=1) <= pl.radius), "outside disk"
    return xy


def assert_formation_rules(s: Scenario, placed: list[int]) -> None:
    assert isinstance(s.task, FormationTask)
    xy = assert_clear(s, placed)
    limit = s.world.sensing_radius - s.task.connectivity_buffer
    for a, b in s.task.edges:
        assert math.dist(xy[s.index_of(a)], xy[s.index_of(b)]) < limit, f"edge {a}-{b} too long"
    # Components of the desired graph are placed near each other: the start is connected.
    graph = squareform(pdist(xy)) < s.world.sensing_radius
    assert connected_components(graph, directed=False)[0] == 1


def assert_rendezvous_rules(s: Scenario, placed: list[int]) -> None:
    assert isinstance(s.task, RendezvousTask)
    xy = assert_clear(s, placed)
    limit = s.world.sensing_radius - s.task.connectivity_buffer
    _, labels = connected_components(squareform(pdist(xy)) < limit, directed=False)
    rooted = {labels[s.index_of(a)] for a in s.task.informed}
    assert set(labels) <= rooted, "a robot not linked to an informed robot"
    theta = s.starts_array()[placed, 2]
    assert np.all((-math.pi <= theta) & (theta < math.pi))


@settings(max_examples=50)
@given(seed=st.integers(0, 2**32 - 1))
def test_formation_placement_meets_every_rule(seed: int) -> None:
    assert_formation_rules(parse_scenario(uf_doc(seed)), list(range(20)))


@settings(max_examples=50)
@given(seed=st.integers(0, 2**32 - 1))
def test_rendezvous_placement_meets_every_rule(seed: int) -> None:
    doc = rendezvous_doc(starts=False)
    doc["seed"] = seed
    doc["world"]["obstacles"] = [[0.5, 0.5], [-1.0, 0.0], [1.5, -1.0]]
    assert_rendezvous_rules(parse_scenario(doc), list(range(6)))


def test_placement_is_deterministic_for_a_seed_and_differs_across_seeds() -> None:
    first = parse_scenario(uf_doc(7)).starts_array()
    random.seed(1)
    np.random.seed(1)  # global randomness must play no part
    assert np.array_equal(parse_scenario(uf_doc(7)).starts_array(), first)
    assert not np.allclose(parse_scenario(uf_doc(8)).starts_array(), first)
    r = [parse_scenario(dict(rendezvous_doc(starts=False), seed=k)).starts_array()
         for k in (1, 1, 2)]
    assert np.array_equal(r[0], r[1]) and not np.allclose(r[0], r[2])


def test_placement_leaves_global_random_state_alone() -> None:
    np_state, py_state = np.random.get_state(), random.getstate()
    parse_scenario(uf_doc(3))
    after = np.random.get_state()
    assert all(np.array_equal(a, b) for a, b in zip(np_state, after, strict=True))
    assert random.getstate() == py_state


def test_given_starts_are_kept() -> None:
    doc = uf_doc(2)
    given_starts = {"u0": [-1.0, -2.0], "u1": [-0.3, -2.2], "f8": [-2.0, 0.5]}
    for a in doc["agents"]:
        if a["id"] in given_starts:
            a["start"] = given_starts[a["id"]]
    s = parse_scenario(doc)
    for aid, start in given_starts.items():
        assert s.agents[s.index_of(aid)].start == start
    placed = [i for i, a in enumerate(s.agents) if a.id not in given_starts]
    assert_formation_rules(s, placed)


def test_rendezvous_with_a_given_informed_robot() -> None:
    doc = rendezvous_doc(starts=False)
    doc["agents"][0]["start"] = [2.0, 2.0, 1.0]
    s = parse_scenario(doc)
    assert s.agents[0].start == [2.0, 2.0, 1.0]
    assert_rendezvous_rules(s, list(range(1, 6)))


def test_components_of_the_desired_graph_start_connected() -> None:
    doc = formation_doc(n=6, starts=False)
    doc["task"]["edges"] = [["a0", "a1"], ["a1", "a2"], ["a3", "a4"], ["a4", "a5"]]
    for seed in range(10):
        assert_formation_rules(parse_scenario(dict(doc, seed=seed)), list(range(6)))


def test_a_grid_shape_is_placed_through_guidance() -> None:
    s = parse_scenario(grid_doc(10, radius=9.0))
    assert_formation_rules(s, list(range(100)))


def test_all_starts_given_is_a_no_op() -> None:
    s = Scenario.model_validate(formation_doc())
    assert resolve_starts(s) is s


def test_no_placement_section() -> None:
    doc = formation_doc(starts=False)
    del doc["placement"]
    with pytest.raises(PlacementError) as info:
        resolve_starts(Scenario.model_validate(doc))
    assert info.value.problems[0].path == "placement"


def test_too_many_agents_for_the_disk_fails_at_once() -> None:
    doc = formation_doc(n=200, starts=False)
    doc["placement"]["radius"] = 1.0
    started = time.perf_counter()
    with pytest.raises(PlacementError) as info:
        parse_scenario(doc)
    assert time.perf_counter() - started < 1.0
    (p,) = info.value.problems
    assert p.path == "placement" and "fit at most" in p.message


def test_infeasible_placement_says_what_failed() -> None:
    doc = formation_doc(n=4, starts=False)
    doc["task"]["edges"] = []
    doc["placement"].update(radius=0.3, max_attempts=50)  # 4 points > 0.4 m apart: barely
    with pytest.raises(PlacementError) as info:
        parse_scenario(doc)
    (p,) = info.value.problems
    assert p.path == "placement"
    assert "could not place 4 agents in a disk of radius 0.3 m" in p.message
    assert "every pair farther than 0.4 m" in p.message
    assert "attempts" in p.message and "placement.radius" in p.message


def test_crowded_rendezvous_gives_up_early() -> None:
    """Restarts cannot fix a disk that is far too small: no need to run all 1000."""
    doc = rendezvous_doc(n=300, starts=False)
    doc["world"]["workspace_radius"] = 20.0
    doc["placement"]["radius"] = 3.6
    started = time.perf_counter()
    with pytest.raises(PlacementError, match="the disk is too crowded"):
        parse_scenario(doc)
    assert time.perf_counter() - started < 10.0


def test_obstacles_covering_the_disk() -> None:
    doc = formation_doc(n=2, starts=False)
    doc["world"]["obstacles"] = [[x * 0.3, y * 0.3] for x in range(-5, 6) for y in range(-5, 6)]
    doc["placement"].update(radius=1.0, max_attempts=20)
    with pytest.raises(PlacementError, match="obstacles"):
        parse_scenario(doc)


def test_twenty_agents_well_under_a_second() -> None:
    started = time.perf_counter()
    for seed in range(5):
        parse_scenario(uf_doc(seed))
    assert (time.perf_counter() - started) / 5 < 0.5


@pytest.mark.parametrize("kind", ["rendezvous", "grid"])
def test_a_thousand_agents_in_a_few_seconds(kind: str) -> None:
    if kind == "grid":
        doc = grid_doc(32)
    else:
        doc = rendezvous_doc(n=1000, starts=False)
        doc["world"]["workspace_radius"] = 40.0
        doc["placement"]["radius"] = 20.0
    started = time.perf_counter()
    s = parse_scenario(doc)
    assert time.perf_counter() - started < 10.0  # ~0.5 s alone; the machine is shared
    placed = list(range(len(s.agents)))
    if kind == "grid":
        assert_formation_rules(s, placed)
    else:
        assert_rendezvous_rules(s, placed)
