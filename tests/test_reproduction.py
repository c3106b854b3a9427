"""The paper's two simulations, reproduced: the guarantees show up, measured."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import load_scenario, parse_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


@pytest.fixture(scope="module")
def uf():  # type: ignore[no-untyped-def]
    return run_inprocess(load_scenario(SCENARIOS / "uf_formation.yaml"))


@pytest.fixture(scope="module")
def rendezvous():  # type: ignore[no-untyped-def]
    return run_inprocess(load_scenario(SCENARIOS / "unicycle_rendezvous.yaml"))


def test_uf_keeps_connectivity_avoids_collisions_and_converges(uf) -> None:  # type: ignore[no-untyped-def]
    sim, outcome = uf
    series = sim.series.arrays()
    assert sim.tick == 500
    assert np.all(series["fiedler"] > 0.0), "the Fiedler value must stay positive at every tick"
    assert np.all(series["connected"] == 1.0)
    m = outcome.metrics
    assert m["edges_broken"] == 0
    assert m["min_pair_distance"] > 0.0 and m["min_obstacle_distance"] > 0.0
    assert m["min_boundary_distance"] > 0.0
    assert m["final_error"] < 1e-3 and m["converged"]


def test_uf_final_shape_matches_the_letters(uf) -> None:  # type: ignore[no-untyped-def]
    sim, _ = uf
    shape = np.array([sim.scenario.task.shape[a] for a in sim.agent_ids])
    final = sim.pose[:, :2]
    # Up to a translation, the agents sit on the letters.
    offset = (final - shape).mean(axis=0)
    assert np.abs(final - shape - offset).max() < 1e-3


def test_rendezvous_connected_and_every_robot_at_the_goal(rendezvous) -> None:  # type: ignore[no-untyped-def]
    sim, outcome = rendezvous
    series = sim.series.arrays()
    assert np.all(series["fiedler"] > 0.0) and np.all(series["connected"] == 1.0)
    distances = np.hypot(*sim.pose[:, :2].T)
    assert distances.max() < 0.05
    assert outcome.metrics["min_boundary_distance"] > 0.0


def test_paper_law_does_not_reach_the_goal_heading(rendezvous) -> None:  # type: ignore[no-untyped-def]
    """Measured (docs/heading.md): the published law leaves headings far from theta*."""
    _, outcome = rendezvous
    assert outcome.metrics["final_heading_error"] > 1.0


def test_reverse_mode_reaches_the_goal_heading() -> None:
    doc = yaml.safe_load((SCENARIOS / "unicycle_rendezvous.yaml").read_text())
    doc["task"]["heading_mode"] = "reverse"
    sim, outcome = run_inprocess(parse_scenario(doc))
    m = outcome.metrics
    assert m["connected_throughout"] and m["converged"]
    assert m["final_heading_error"] < 0.05
    assert np.hypot(*sim.pose[:, :2].T).max() < 0.05


def test_same_scenario_same_trajectory_bit_for_bit() -> None:
    scenario = load_scenario(SCENARIOS / "unicycle_rendezvous.yaml")
    a, _ = run_inprocess(scenario)
    b, _ = run_inprocess(load_scenario(SCENARIOS / "unicycle_rendezvous.yaml"))
    ta, tb = a.trajectory(), b.trajectory()
    for key in ("t", "pose", "control"):
        assert ta[key].tobytes() == tb[key].tobytes()
