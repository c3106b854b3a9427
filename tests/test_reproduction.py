"""The paper's two simulations, reproduced: the guarantees show up, measured, and the
README's Results give the numbers these runs make, as printed."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from scenkit import ROOT, SCENARIOS, paper
from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import load_scenario, parse_scenario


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


@pytest.fixture(scope="module")
def reverse():  # type: ignore[no-untyped-def]
    doc = paper("unicycle_rendezvous")
    doc["task"]["heading_mode"] = "reverse"
    return run_inprocess(parse_scenario(doc))


def test_reverse_mode_reaches_the_goal_heading(reverse) -> None:  # type: ignore[no-untyped-def]
    sim, outcome = reverse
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


# -- the README's figures -----------------------------------------------------------------


def readme_text() -> str:
    """README.md with each run of whitespace made one space (sentences wrap)."""
    return " ".join((ROOT / "README.md").read_text().split())


def readme_row(label: str) -> list[str]:
    """The cells after the first of the README's table row that starts with ``label``."""
    lines = (ROOT / "README.md").read_text().splitlines()
    rows = [x for x in lines if x.startswith(f"| {label}")]
    assert len(rows) == 1, f"README.md: expected one table row '| {label}...', got {rows}"
    return [cell.strip() for cell in rows[0].strip().strip("|").split("|")][1:]


def sci(x: float) -> str:
    """As the README prints small numbers: two digits, 1.8e-8 (not 1.8e-08)."""
    mantissa, exponent = f"{x:.1e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def as_printed(m: dict[str, Any], *, pair: str, obstacle: str, error: str) -> list[str]:
    """A row of the README's table of the paper's simulations, from a run's metrics."""
    assert m["converged"] and m["status"] == "completed"
    return [f"{m['fiedler_min']:.3f}", "yes" if m["connected_throughout"] else "no",
            str(m["edges_broken"]), pair, obstacle, error, f"{m['convergence_time']:.1f} s"]


def test_readme_figures_of_the_uf_formation(uf) -> None:  # type: ignore[no-untyped-def]
    m = uf[1].metrics
    assert readme_row("UF formation") == as_printed(
        m, pair=f"{m['min_pair_distance']:.3f} m", obstacle=f"{m['min_obstacle_distance']:.3f} m",
        error=f"{sci(m['final_error'])} (sum of squared edge errors)")


def test_readme_figures_of_the_rendezvous(rendezvous) -> None:  # type: ignore[no-untyped-def]
    m = rendezvous[1].metrics
    assert m["min_obstacle_distance"] is None  # the scenario has no obstacles: "-"
    assert readme_row("rendezvous") == as_printed(
        m, pair=f"(rendezvous: {m['min_pair_distance']:g})", obstacle="-",
        error=f"{sci(m['final_error'])} m (max distance to p*)")
    *first, last = [f"{abs(e):.2f}" for e in m["final_heading_errors"]]
    said = f"final heading errors of the six robots are {', '.join(first)} and {last} rad"
    assert said in readme_text()


def test_readme_figures_of_the_reverse_heading_mode(reverse) -> None:  # type: ignore[no-untyped-def]
    sim, outcome = reverse
    heading = sci(outcome.metrics["final_heading_error"])
    distance = sci(float(np.hypot(*sim.pose[:, :2].T).max()))
    said = f"all six end within {heading} rad of theta* and {distance} m of p*"
    assert said in readme_text()
