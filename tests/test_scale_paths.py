"""The world's fast paths at scale give the same bits as the plain ones they replace.

* the state message packed straight from the arrays, against msgpack of its lists;
* a host's commands taken as one slice, against one agent at a time;
* lambda_2 and connectivity kept for an unchanged graph, and warm-started for a
  changed one, against computing them from nothing;
* the sensor's pairs from kept candidates, against a search from nothing;
* an agent's paper law stepped on the sensor's reading, against the public Reading.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import tether_core.graph as graph_module
from tether_agent.api import Command, Reading
from tether_agent.laws import Formation
from tether_agent.team import Team
from tether_bus.codec import pack, pack_arrays
from tether_bus.hostwire import host_command_message
from tether_core.controllers import Command as CoreCommand
from tether_core.graph import GraphMetrics, fiedler_value, is_connected
from tether_core.neighbours import NeighbourLists
from tether_core.sensing import SensorModel
from tether_schemas.loading import load_scenario, parse_scenario
from tether_world.inbox import CommandInbox
from tether_world.service import state_message, state_payload
from tether_world.simulation import Simulation

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
from scenarios import formation, rendezvous

ROOT = Path(__file__).resolve().parent.parent

FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)


def sensor_of(n: int, workspace: float = 40.0, radius: float = 2.0,
              obstacles: np.ndarray | None = None) -> SensorModel:
    """The sensor of ``n`` uninformed agents a0, a1, ..."""
    return SensorModel(tuple(f"a{k}" for k in range(n)), workspace, radius,
                       np.zeros((0, 2)) if obstacles is None else obstacles, (False,) * n)


@given(hnp.arrays(np.float64, hnp.array_shapes(min_dims=1, max_dims=2, min_side=0,
                                               max_side=20), elements=FLOATS))
def test_arrays_pack_as_their_lists(a: np.ndarray) -> None:
    message = {"kind": "x", "a": a, "n": 3, "ids": ["a0"]}
    assert pack_arrays(message) == pack({**message, "a": a.tolist()})


@settings(max_examples=200)
@given(hnp.arrays(np.int64, hnp.array_shapes(min_dims=2, max_dims=2, min_side=0, max_side=40),
                  elements=st.sampled_from([0, 1, 127, 128, 255, 256, 65_535, 65_536,
                                            2**32 - 1, 2**32, -1, -129])))
def test_index_arrays_pack_as_their_lists(a: np.ndarray) -> None:
    """A state's message links (pairs of agent indices): every msgpack int form, at its
    edges, and what the fast path leaves to msgpack (negatives, 2**32 and more)."""
    assert pack_arrays({"links": a}) == pack({"links": a.tolist()})


def test_long_arrays_and_maps_pack_as_their_lists() -> None:
    """Headers past the fix forms: 16 and 65,536 items, 16 keys."""
    for n in (15, 16, 65_535, 65_536):
        a = np.arange(n, dtype=np.float64)
        assert pack_arrays({"a": a}) == pack({"a": a.tolist()}), n
    wide = {f"k{k}": np.full((2, 17), 0.5) for k in range(16)}
    assert pack_arrays(wide) == pack({k: v.tolist() for k, v in wide.items()})


def test_the_state_message_is_packed_straight_to_the_same_bytes() -> None:
    for doc in (formation(30), rendezvous(30)):
        sim = Simulation(parse_scenario(doc))
        assert state_payload(sim) == pack(state_message(sim))  # tick 0: no command yet
        control = np.random.default_rng(1).normal(size=(sim.n, 2))
        sim.step(control, None)  # phi NaN: no phi given
        assert state_payload(sim) == pack(state_message(sim))
        sim.step(control, np.linspace(0.0, 1.0, sim.n))
        assert state_payload(sim) == pack(state_message(sim))


def host_inbox() -> tuple[CommandInbox, np.ndarray, np.ndarray]:
    ids = tuple(f"a{k}" for k in range(8))
    inbox = CommandInbox("r", ids, {"h0": {0, 1, 2, 3}, "h1": {4, 5, 6, 7}})
    rng = np.random.default_rng(2)
    return inbox, rng.normal(size=(8, 2)), rng.normal(size=8)


def offer(inbox: CommandInbox, host: str, tick: int, rows: list[int], control: np.ndarray,
          phi: np.ndarray) -> None:
    inbox.offer_host(f"tether/r/hosts/{host}/command",
                     pack(host_command_message(tick, np.array(rows), control[rows], phi[rows])))


def test_a_tick_every_host_answered_leaves_the_inbox_as_arrays() -> None:
    inbox, control, phi = host_inbox()
    inbox.open(5)
    offer(inbox, "h1", 5, [4, 5, 6, 7], control, phi)
    offer(inbox, "h0", 5, [3, 1, 0, 2], control, phi)  # any order within a host
    got = inbox.wait_answers(0.0)
    assert isinstance(got, tuple)
    assert got[0].tobytes() == control.tobytes() and got[1].tobytes() == phi.tobytes()
    assert inbox.take_drops() == []


def test_a_host_message_with_a_repeat_or_a_lost_agent_goes_one_by_one() -> None:
    inbox, control, phi = host_inbox()
    inbox.open(5, ignore={6})
    offer(inbox, "h0", 5, [0, 1, 1, 2], control, phi)  # agent 1 twice: the first counts
    offer(inbox, "h1", 5, [4, 5, 6, 7], control, phi)  # 6's command is lost to a fault
    got = inbox.wait_answers(0.0)
    assert isinstance(got, dict) and sorted(got) == [0, 1, 2, 4, 5, 7]
    assert all(got[k].control == tuple(control[k]) and got[k].phi == phi[k] for k in got)
    drops = {reason: n for _, reason, n in inbox.take_drops()}
    assert drops == {"duplicate": 1, "fault_injected": 1}


def one_edge_less(pi: np.ndarray, pj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    keep = np.ones(len(pi), dtype=bool)
    keep[[0, int(np.flatnonzero((pi == pj[0]) & (pj == pi[0]))[0])]] = False
    return pi[keep], pj[keep]


def test_lambda_2_of_an_unchanged_graph_is_kept_and_of_a_changed_one_computed() -> None:
    sim = Simulation(parse_scenario(formation(300)))
    graph = GraphMetrics(sim.n)
    pi, pj = sim._found.pairs
    first = graph.fiedler(pi, pj)
    assert abs(first - fiedler_value(sim.n, pi, pj)) <= 1e-12 * first
    assert graph.connected(pi, pj)
    assert graph.fiedler(pi.copy(), pj.copy()) == first and graph.computed == 1
    ci, cj = one_edge_less(pi, pj)
    changed = graph.fiedler(ci, cj)
    assert graph.computed == 2 and changed != first
    assert abs(changed - fiedler_value(sim.n, ci, cj)) <= 1e-12 * changed
    assert graph.connected(ci, cj) == is_connected(sim.n, ci, cj)
    assert graph.factorised == 1  # the first graph's factorisation served the second


def test_lambda_2_along_a_walk_agrees_with_solving_each_graph_from_nothing() -> None:
    """400 agents in a random walk: their graph changes by a few pairs a state."""
    rng = np.random.default_rng(5)
    n = 400
    sensor = sensor_of(n)
    graph = GraphMetrics(n)
    positions = np.stack(np.meshgrid(np.arange(20.0), np.arange(20.0)), axis=-1).reshape(n, 2) * 0.8
    for _ in range(40):
        positions = positions + rng.normal(0.0, 0.02, (n, 2))
        (pi, pj), _ = sensor.scan(positions)
        value = graph.fiedler(pi, pj)
        assert abs(value - fiedler_value(n, pi, pj)) <= 1e-10 * value
    assert graph.computed > 20 and graph.factorised <= 4  # the factorisation is reused


def test_lambda_2_after_a_partition_heals_is_that_of_the_healed_graph() -> None:
    """Two grids joined by one row's pairs, then cut apart, then joined by another row:
    the joined graph's Fiedler vector is the cut between them, far from the grids'
    own modes; its value is the one solved from nothing."""
    side = np.stack(np.meshgrid(np.arange(15.0), np.arange(15.0)), axis=-1).reshape(-1, 2)
    n = 2 * len(side)
    sensor = sensor_of(n, workspace=80.0, radius=1.5)
    graph = GraphMetrics(n)
    for gap, row in ((15.6, 3.0), (40.0, 3.0), (15.6, 11.0)):
        other = side + np.array([gap, 0.0])
        other[other[:, 1] == row, 0] -= 0.4  # one row reaches across the gap
        (pi, pj), _ = sensor.scan(np.concatenate([side, other]))
        value = graph.fiedler(pi, pj)
        want = fiedler_value(n, pi, pj)
        assert abs(value - want) <= 1e-10 * max(want, 1e-300), (gap, value, want)


def test_a_warm_solve_that_does_not_converge_is_done_from_nothing(
        monkeypatch: pytest.MonkeyPatch) -> None:
    sim = Simulation(parse_scenario(formation(300)))
    monkeypatch.setattr(graph_module, "MAX_ITERATIONS", 1)
    graph = GraphMetrics(sim.n)
    pairs = sim._found.pairs
    assert graph.fiedler(*pairs) == fiedler_value(sim.n, *pairs)  # the same bits
    assert graph.factorised == 2  # tried twice, then solved from nothing


def test_neighbour_lists_find_the_sensors_pairs_state_after_state() -> None:
    """A random walk of 400 agents among 300 obstacles, with steps small (the lists are
    re-tested), large (searched again) and single far jumps: every state's pairs, their
    nearest distance and the obstacle pairs are the sensor's own, bit for bit."""
    rng = np.random.default_rng(3)
    n = 400
    sensor = sensor_of(n, obstacles=rng.uniform(-15.0, 15.0, (300, 2)))
    lists = NeighbourLists(sensor)
    positions = rng.uniform(-15.0, 15.0, (n, 2))
    for step in range(60):
        size = (0.005, 0.02, 0.3)[step % 3]
        positions = positions + rng.normal(0.0, size, (n, 2))
        if step % 7 == 0:
            positions[rng.integers(n)] += 1.5  # one agent jumps
        found = lists.scan(positions)
        (pi, pj), nearest = sensor.scan(positions)
        (oi, oj), (fi, fj) = sensor.obstacle_pairs(positions), found.obstacles
        assert found.pairs[0].tobytes() == pi.tobytes()
        assert found.pairs[1].tobytes() == pj.tobytes()
        assert found.nearest == nearest
        assert fi.tobytes() == oi.tobytes() and fj.tobytes() == oj.tobytes()
        want = sensor.read_batch(step, 0.0, np.c_[positions, np.zeros(n)])
        got = sensor.read_batch(step, 0.0, np.c_[positions, np.zeros(n)], found.pairs,
                                found.obstacles, found.neighbor_rel, found.obstacle_rel)
        assert got.neighbor_rel.tobytes() == want.neighbor_rel.tobytes()
        assert got.obstacle_rel.tobytes() == want.obstacle_rel.tobytes()
    assert 10 < lists.searches < 50  # re-tested in between, searched again when moved


def test_lists_that_are_never_searched_again_would_miss_pairs() -> None:
    """The test above can fail: lists kept however far the agents move lose pairs."""
    rng = np.random.default_rng(4)
    n = 400
    sensor = sensor_of(n)
    lists = NeighbourLists(sensor)
    positions = rng.uniform(-15.0, 15.0, (n, 2))
    lists.scan(positions)
    lists.margin = 1e9  # never stale
    positions = positions + rng.normal(0.0, 0.5, (n, 2))
    assert len(lists.scan(positions).pairs[0]) < len(sensor.scan(positions)[0][0])


class OwnStep(Formation):
    """A paper law with a step of its own: that step is what the team must call."""

    def step(self, reading: Reading) -> Command:
        return Command(control=(1.0, -1.0))


def test_an_agent_steps_the_paper_law_on_its_own_reading_unless_step_is_overridden(
) -> None:
    """The team hands the paper's laws the sensor's reading as it is (no public Reading
    in between): the same command as through step(Reading); a subclass's own step wins."""
    scenario = load_scenario(ROOT / "scenarios" / "uf_formation.yaml")
    sim = Simulation(scenario)
    readings = sim.readings()
    team = Team(scenario, range(sim.n))
    reference = Team(scenario, range(sim.n))
    for k, reading in enumerate(readings):
        got = team.answer_one(k, reading)
        law = reference.controllers[k]
        want = law.step(Reading.of(reading))
        assert isinstance(got, CoreCommand)
        assert got.control == want.control and got.phi == want.phi
    assert Formation._plain and not OwnStep._plain
    mine = OwnStep(team.controllers[0].agent, Formation.Params())
    team.controllers[0] = mine
    got = team.answer_one(0, readings[0])
    assert isinstance(got, CoreCommand) and got.control == (1.0, -1.0)
