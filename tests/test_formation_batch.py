"""The batched formation law equals the scalar law agent by agent, bit for bit."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tether_agent.laws import formation_params
from tether_agent.team import agent_info
from tether_core.formation import formation_control
from tether_core.formation_batch import FormationBatch
from tether_core.reading import from_readings
from tether_schemas.scenario import Scenario
from tether_world.simulation import Simulation

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
from scenarios import formation


def scalar(scenario: Scenario, readings: list, rows: list[int]) -> tuple[np.ndarray, np.ndarray]:
    out, phis = [], []
    for r, k in zip(readings, rows, strict=True):
        control, phi = formation_control(r, formation_params(agent_info(scenario, k)))
        out.append(control)
        phis.append(phi)
    return np.array(out).reshape(-1, 2), np.array(phis)


def batch_of(scenario: Scenario, rows: list[int]) -> FormationBatch:
    index = {a: k for k, a in enumerate(scenario.agent_ids)}
    params = [formation_params(agent_info(scenario, k)) for k in rows]
    return FormationBatch.build(params, rows, index)


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def jittered(n: int, seed: int, scale: float) -> Scenario:
    doc = formation(n, seed=seed)
    rng = np.random.default_rng(seed + 100)
    for agent in doc["agents"]:
        agent["start"] = [x + float(rng.normal(0, scale)) for x in agent["start"]]
    return Scenario.model_validate(doc)


@pytest.mark.parametrize("n,seed,scale", [(20, 0, 0.0), (49, 1, 0.25), (300, 2, 0.4)])
def test_whole_batch_equals_scalar_law(n: int, seed: int, scale: float) -> None:
    scenario = jittered(n, seed, scale)
    sim = Simulation(scenario)
    batch = sim.sensor.read_batch(0, 0.0, sim.pose)
    control, phi = batch_of(scenario, list(range(n))).control(batch)
    want_control, want_phi = scalar(scenario, batch.readings(scenario.agent_ids), list(range(n)))
    assert same_bits(control, want_control)
    assert same_bits(phi, want_phi)


@given(seed=st.integers(0, 10_000), lo=st.integers(0, 40), size=st.integers(1, 9),
       scale=st.sampled_from([0.0, 0.1, 0.3, 0.6, 1.5]))
def test_any_share_of_the_agents_equals_scalar_law(seed: int, lo: int, size: int,
                                                   scale: float) -> None:
    """A host's share (any contiguous rows), on perturbed states where constraints are
    touched, neighbours missing and buffers entered, gives the scalar law's bits."""
    scenario = jittered(49, seed % 7, scale)
    rng = np.random.default_rng(seed)
    pose = scenario.starts_array() + rng.normal(0, scale, (49, 3)) * [1, 1, 0]
    sim = Simulation(scenario)
    full = sim.sensor.read_batch(3, 0.3, pose)
    hi = min(lo + size, 49)
    share = full.rows(lo, hi)
    control, phi = batch_of(scenario, list(range(lo, hi))).control(share)
    want_control, want_phi = scalar(scenario, share.readings(scenario.agent_ids),
                                    list(range(lo, hi)))
    assert same_bits(control, want_control)
    assert same_bits(phi, want_phi)


def test_batch_round_trips_through_readings() -> None:
    scenario = jittered(30, 3, 0.3)
    sim = Simulation(scenario)
    batch = sim.sensor.read_batch(0, 0.0, sim.pose)
    index = {a: k for k, a in enumerate(scenario.agent_ids)}
    back = from_readings(batch.readings(scenario.agent_ids), list(range(30)), index)
    for name in ("starts", "neighbor", "neighbor_rel", "neighbor_heading", "obstacle_starts",
                 "obstacle_rel", "boundary", "heading", "informed", "position"):
        assert same_bits(getattr(back, name), getattr(batch, name)), name
