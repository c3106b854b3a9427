"""The batched rendezvous law equals the scalar law robot by robot, bit for bit, over many
ticks: informed robots and followers in one batch, both heading modes, robots that see no
one, ticks on which only some robots get a reading, and memories that move between the
batch law and the robots' own scalar laws."""

from __future__ import annotations

import math
import random
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

import tether_agent.laws as laws
import tether_core.rendezvous_batch as rendezvous_batch
from tether_agent.api import Batch, Reading
from tether_agent.laws import Rendezvous, rendezvous_params
from tether_agent.team import Team, agent_info
from tether_core.controllers import RendezvousController
from tether_core.reading import BatchReading
from tether_core.rendezvous import RendezvousParams
from tether_core.rendezvous_batch import RendezvousBatch, _py_sum
from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import parse_scenario
from tether_schemas.scenario import Scenario
from tether_world.simulation import Simulation

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
from scenarios import rendezvous

ROOT = Path(__file__).resolve().parent.parent


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


# -- scenarios ------------------------------------------------------------------------------


def grid(n: int, duration: float, seed: int, mode: str) -> dict[str, Any]:
    """bench's rendezvous(n), its grid shrunk to 0.9 m and jittered: on the 1 m grid the
    robots two cells apart sit exactly at R_s, so every follower's phi is 1 and none moves."""
    doc = rendezvous(n, duration=duration, seed=seed)
    doc["task"]["heading_mode"] = mode
    rng = np.random.default_rng(seed)
    for agent in doc["agents"]:
        x, y, theta = agent["start"]
        agent["start"] = [round(0.9 * x + float(rng.normal(0, 0.02)), 6),
                          round(0.9 * y + float(rng.normal(0, 0.02)), 6), theta]
    return doc


def paper_scenario(duration: float, mode: str) -> dict[str, Any]:
    doc: dict[str, Any] = yaml.safe_load(
        (ROOT / "scenarios" / "unicycle_rendezvous.yaml").read_text())
    doc["time"]["duration"] = duration
    doc["task"]["heading_mode"] = mode
    return doc


def with_faults(doc: dict[str, Any]) -> dict[str, Any]:
    """Sensor drops (the informed robot's too) and a partition: ticks whose batch holds
    only some of the robots."""
    doc["faults"] = [
        {"kind": "drop_messages", "agent": "a3", "channel": "sensor", "probability": 0.5,
         "from": 0.5, "to": 3.0},
        {"kind": "drop_messages", "agent": "a0", "channel": "sensor", "probability": 0.3,
         "from": 0.5, "to": 3.0},
        {"kind": "partition", "agents": [f"a{k}" for k in range(10, 40)], "from": 1.0,
         "to": 1.6},
    ]
    return doc


def mixed_modes(doc: dict[str, Any]) -> dict[str, Any]:
    """Every third robot (the informed one too) in reverse mode, the others in paper mode."""
    for k, agent in enumerate(doc["agents"]):
        if k % 3 == 0:
            agent["controller"] = {"use": "rendezvous", "params": {"heading_mode": "reverse"}}
    return doc


def trajectory(doc: dict[str, Any], small_batch: int, monkeypatch: pytest.MonkeyPatch,
               calls: list[int] | None = None) -> dict[str, np.ndarray]:
    """The in-process run of ``doc`` with laws.SMALL_BATCH = ``small_batch`` (the batch
    law's rows per call appended to ``calls``)."""
    monkeypatch.setattr(laws, "SMALL_BATCH", small_batch)
    if calls is not None:
        vectorised = RendezvousBatch.control

        def counted(self: RendezvousBatch, b: BatchReading) -> Any:
            calls.append(b.n)
            return vectorised(self, b)

        monkeypatch.setattr(RendezvousBatch, "control", counted)
    sim, outcome = run_inprocess(parse_scenario(doc))
    monkeypatch.undo()
    assert outcome.status == "completed", outcome
    return dict(sim.trajectory())


SCALAR = 10**9  # SMALL_BATCH that keeps every tick on the scalar law

RUNS = [
    ("grid40_paper", lambda: grid(40, 30.0, 1, "paper"), 24),
    ("grid40_reverse", lambda: grid(40, 30.0, 1, "reverse"), 24),
    ("grid120_faults_paper", lambda: with_faults(grid(120, 4.0, 2, "paper")), 24),
    ("grid120_faults_reverse", lambda: with_faults(grid(120, 4.0, 2, "reverse")), 24),
    # the scalar law on the partition's ticks (90 robots get readings), the batch law on
    # the others (some of them with a robot less): the memories go back and forth
    ("grid120_handover", lambda: with_faults(grid(120, 4.0, 2, "reverse")), 91),
    ("grid60_mixed_modes", lambda: mixed_modes(grid(60, 8.0, 3, "paper")), 24),
    # the paper's six robots, batched although they are fewer than SMALL_BATCH: 60 s, to
    # the arrival (where reverse mode's hand-over to theta* acts)
    ("paper_scenario_paper", lambda: paper_scenario(60.0, "paper"), 1),
    ("paper_scenario_reverse", lambda: paper_scenario(60.0, "reverse"), 1),
]


@pytest.mark.parametrize(("name", "make", "small_batch"), RUNS, ids=[r[0] for r in RUNS])
def test_in_process_run_equals_the_scalar_law(name: str, make: Any, small_batch: int,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    batched = trajectory(make(), small_batch, monkeypatch, calls)
    scalar = trajectory(make(), SCALAR, monkeypatch)
    for key in ("pose", "control", "phi"):
        assert same_bits(batched[key], scalar[key]), key
    ticks = len(batched["control"])
    assert calls, "the batch law never ran"
    n = batched["pose"].shape[1]
    if name == "grid120_handover":
        assert 0 < len(calls) < ticks and min(calls) < n  # the batch law on some ticks
    elif "faults" in name:
        assert len(calls) == ticks and min(calls) < n  # some ticks on a subset
    else:
        assert calls == [n] * ticks
    assert np.abs(batched["control"]).max() > 0.1  # it moved


def test_the_paper_scenario_moves_and_arrives_in_reverse_mode(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The reverse-mode runs above reach the arrival blend (followers within a few
    _FOLLOWER_ARRIVAL of each other, the informed robot within sqrt(eps) of p*)."""
    run = trajectory(paper_scenario(60.0, "reverse"), 1, monkeypatch)
    last = run["pose"][-1]
    assert np.ptp(last[:, 0]) < 0.05 and np.ptp(last[:, 1]) < 0.05
    assert math.hypot(last[0, 0], last[0, 1]) < 0.1


# -- the robots' memories between the batch law and their own ----------------------------


def test_memories_follow_each_robot_between_batch_and_own_steps() -> None:
    """Tick after tick, a random mix of: the whole batch, a subset of it, a batch below
    SMALL_BATCH (the scalar loop), and robots stepped one by one (as with noisy readings);
    every robot's answers equal its lone scalar controller's, which sees its readings only."""
    doc = mixed_modes(grid(40, 1.0, 5, "reverse"))
    scenario = parse_scenario(doc)
    n = len(scenario.agents)
    team = Team(scenario, range(n))
    members = [team.controllers[k] for k in range(n)]
    assert all(isinstance(c, Rendezvous) for c in members)
    alone = [RendezvousController(c.law.params) for c in members if isinstance(c, Rendezvous)]
    sim = Simulation(scenario)
    pose = sim.pose.copy()
    rng = random.Random(7)
    ids = scenario.agent_ids
    used_batch = 0
    for tick in range(150):
        t = tick * scenario.time.dt
        full = sim.sensor.read_batch(tick, t, pose)
        how = rng.choice(["all", "all", "subset", "small", "each"])
        rows = list(range(n)) if how == "all" else sorted(rng.sample(range(n), {
            "subset": 30, "small": 10, "each": 12}[how]))
        b = full.without(sorted(set(range(n)) - set(rows))) if len(rows) < n else full
        if how == "each":
            got = [c.step(Reading.of(r)) for c, r in zip(
                [members[k] for k in rows], b.readings(ids), strict=True)]
            control = np.array([c.control for c in got])
            phi = np.array([c.phi for c in got])
        else:
            answer = Rendezvous.step_batch([members[k] for k in rows], Batch(b, ids))
            if isinstance(answer, tuple):
                used_batch += 1
                control, phi = answer
            else:
                control = np.array([c.control for c in answer])
                phi = np.array([c.phi for c in answer])
        want = [alone[k].step(r) for k, r in zip(rows, b.readings(ids), strict=True)]
        assert same_bits(control, np.array([c.control for c in want])), (tick, how)
        assert same_bits(phi, np.array([c.phi for c in want])), (tick, how)
        # move the robots that answered (unicycle Euler step), so that the states vary
        v, w = control[:, 0], control[:, 1]
        theta = pose[rows, 2]
        pose[rows, 0] += 0.1 * v * np.cos(theta)
        pose[rows, 1] += 0.1 * v * np.sin(theta)
        pose[rows, 2] = (theta + 0.1 * w + math.pi) % (2 * math.pi) - math.pi
    assert used_batch > 60


# -- random readings ---------------------------------------------------------------------

RS, D1, D2 = 2.0, 0.4, 0.4


def _distance(rng: np.random.Generator) -> float:
    """A neighbour's distance: anywhere in range, in the escape region, on its edges, at
    R_s exactly, very close (arrival), or on top of the robot."""
    kind = rng.integers(8)
    return float([rng.uniform(0, RS), rng.uniform(RS - D2, RS), RS, RS - D2,
                  rng.uniform(0, 0.05), 0.0, rng.uniform(0, 1e-3), rng.uniform(0, RS)][kind])


def random_batch(rng: np.random.Generator, agents: list[int], n_total: int, tick: int,
                 t: float, informed: np.ndarray, goal: tuple[float, float]) -> BatchReading:
    """Readings of ``agents`` that no sensor would give all at once but each could: random
    neighbours (some robots see no one), headings, boundary vectors and positions."""
    n = len(agents)
    counts = [int(rng.integers(0, 6)) if rng.random() < 0.85 else 0 for _ in range(n)]
    neighbor: list[int] = []
    rel: list[tuple[float, float]] = []
    for k, c in zip(agents, counts, strict=True):
        others = [j for j in range(n_total) if j != k]
        neighbor += sorted(rng.choice(others, size=c, replace=False).tolist())
        for _ in range(c):
            d, a = _distance(rng), float(rng.uniform(-math.pi, math.pi))
            rel.append((0.0, -0.0) if d == 0.0 and rng.random() < 0.5 else
                       (d * math.cos(a), d * math.sin(a)))
    starts = np.zeros(n + 1, dtype=np.intp)
    np.cumsum(counts, out=starts[1:])
    e = int(starts[-1])
    spread = rng.choice([0.0, 0.01, 0.3, 3.0])  # headings near each other, or not
    heading = rng.uniform(-math.pi, math.pi, n)
    heading[rng.random(n) < 0.1] = math.pi
    near = rng.uniform(0, 1, n) * rng.choice([1e-3, 0.2, 1.0], n)
    angle = rng.uniform(-math.pi, math.pi, n)
    boundary = np.stack([near * np.cos(angle), near * np.sin(angle)], axis=1)
    boundary[rng.random(n) < 0.05] = 0.0
    where = rng.uniform(-3, 3, (n, 2)) * rng.choice([1e-3, 0.1, 1.0], (n, 1)) + goal
    where[rng.random(n) < 0.1] = goal  # at the goal itself
    position = np.where(informed[:, None], where, 0.0)
    return BatchReading(
        tick=tick, t=t, agents=np.asarray(agents, dtype=np.intp), starts=starts,
        neighbor=np.asarray(neighbor, dtype=np.intp),
        neighbor_rel=np.array(rel, dtype=np.float64).reshape(-1, 2),
        neighbor_heading=np.clip(rng.normal(0, spread, e), -math.pi, math.pi),
        obstacle_starts=np.zeros(n + 1, dtype=np.intp), obstacle_rel=np.zeros((0, 2)),
        boundary=boundary, heading=heading, informed=informed.copy(), position=position)


def random_params(rng: np.random.Generator, n: int) -> list[RendezvousParams]:
    alpha = float(rng.choice([1.0, 1.2, 2.0, 0.7]))
    epsilon = float(rng.choice([0.05, 0.1, 1e-4]))
    goal, goal_heading = (0.3, -0.2), float(rng.uniform(-math.pi, math.pi))
    out = []
    for _ in range(n):
        informed = bool(rng.random() < 0.2)
        out.append(RendezvousParams(
            informed, goal if informed else (0.0, 0.0), goal_heading if informed else 0.0,
            alpha, epsilon, 1.0, 2.0, D1, D2, RS,
            "reverse" if rng.random() < 0.5 else "paper"))
    return out


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 40))
def test_random_readings_over_ticks_equal_the_scalar_law(seed: int, n: int) -> None:
    """Random readings for several ticks, each tick a random subset of the robots, with
    gaps (a missed tick: no rate) and repeated times (t not after the memory's)."""
    rng = np.random.default_rng(seed)
    params = random_params(rng, n)
    law = RendezvousBatch.build(params, list(range(n)))
    alone = [RendezvousController(p) for p in params]
    informed = np.array([p.informed for p in params])
    ids = [f"r{k}" for k in range(n + 6)]  # neighbours may be robots outside the batch
    tick, t = 0, 0.0
    for _ in range(8):
        rows = sorted(rng.choice(n, size=int(rng.integers(1, n + 1)), replace=False).tolist())
        b = random_batch(rng, rows, n + 6, tick, t, informed[rows], (0.3, -0.2))
        control, phi = law.control(b)
        want = [alone[k].step(r) for k, r in zip(rows, b.readings(ids), strict=True)]
        assert same_bits(control, np.array([c.control for c in want]).reshape(-1, 2))
        assert same_bits(phi, np.array([c.phi for c in want]))
        for k in range(n):
            assert law.memory(k) == alone[k].memory
        tick += int(rng.choice([1, 1, 1, 2]))
        t += float(rng.choice([0.1, 0.1, 0.1, 0.0, 0.05]))


def test_a_reading_the_scalar_law_rejects_is_rejected() -> None:
    """Where the scalar law raises (an overflowing power, an informed robot without its
    position) the batch law raises the same, and keeps every memory as it was."""
    p = RendezvousParams(True, (0.0, 0.0), 0.0, 1.2, 0.1, 1.0, 2.0, D1, D2, RS, "reverse")
    q = RendezvousParams(False, (0.0, 0.0), 0.0, 1.2, 0.1, 1.0, 2.0, D1, D2, RS, "reverse")
    law = RendezvousBatch.build([p, q], [0, 1])
    first = BatchReading(
        tick=0, t=0.0, agents=np.array([0, 1]), starts=np.array([0, 1, 2]),
        neighbor=np.array([1, 0]), neighbor_rel=np.array([[1.0, 0.0], [-1.0, 0.0]]),
        neighbor_heading=np.zeros(2), obstacle_starts=np.zeros(3, dtype=np.intp),
        obstacle_rel=np.zeros((0, 2)), boundary=np.ones((2, 2)), heading=np.zeros(2),
        informed=np.array([True, False]), position=np.array([[1.0, 0.5], [0.0, 0.0]]))
    law.control(first)
    before = [law.memory(0), law.memory(1)]
    far = BatchReading(**{**first.__dict__, "tick": 1, "t": 0.1,
                          "position": np.array([[1e150, 0.0], [0.0, 0.0]])})
    blind = BatchReading(**{**first.__dict__, "tick": 1, "t": 0.1,
                            "informed": np.array([False, False])})
    for bad, error in ((far, OverflowError), (blind, ValueError)):
        ids = ["a", "b"]
        with pytest.raises(error):
            RendezvousController(p).step(bad.readings(ids)[0])
        with pytest.raises(error):
            law.control(bad)
        assert [law.memory(0), law.memory(1)] == before


# -- Python's sum() ------------------------------------------------------------------------


def _neumaier(values: list[float]) -> float:
    """CPython >= 3.12's sum() of floats (bltinmodule.c), transcribed."""
    total, comp = 0.0, 0.0
    for x in values:
        t = total + x
        comp += (total - t) + x if abs(total) >= abs(x) else (x - t) + total
        total = t
    return total + comp if comp and math.isfinite(comp) else total


FLOATS = st.floats(allow_nan=False, allow_infinity=False, width=64).filter(
    lambda x: abs(x) < 1e300)


@given(st.lists(st.lists(FLOATS | st.sampled_from([0.0, -0.0, 1e16, 1.0, -1e16]),
                         min_size=1, max_size=7), min_size=1, max_size=6),
       st.booleans())
def test_py_sum_is_pythons_sum(rows: list[list[float]], compensated: bool) -> None:
    """_py_sum equals this interpreter's sum(); with either algorithm forced, it equals the
    left-to-right sum or the transcription of CPython 3.12's."""
    width = max(len(r) for r in rows)
    x = np.zeros((len(rows), width))
    mask = np.zeros((len(rows), width), dtype=bool)
    for i, r in enumerate(rows):
        x[i, : len(r)] = r
        mask[i, : len(r)] = True
    got = _py_sum(x, mask)
    assert same_bits(got, np.array([sum(r) for r in rows]))
    saved = rendezvous_batch._COMPENSATED_SUM
    try:
        rendezvous_batch._COMPENSATED_SUM = compensated
        forced = _py_sum(x, mask)
    finally:
        rendezvous_batch._COMPENSATED_SUM = saved
    want = [_neumaier(r) if compensated else _left_to_right(r) for r in rows]
    assert same_bits(forced, np.array(want))


def _left_to_right(values: list[float]) -> float:
    total = 0.0
    for x in values:
        total += x
    return total


def test_build_reads_the_robots_params() -> None:
    scenario = Scenario.model_validate(mixed_modes(grid(30, 1.0, 0, "paper")))
    params = [rendezvous_params(agent_info(scenario, k),
                                "reverse" if k % 3 == 0 else None) for k in range(30)]
    law = RendezvousBatch.build(params, list(range(30)))
    assert law.informed.tolist() == [k == 0 for k in range(30)]
    assert law.reverse.tolist() == [k % 3 == 0 for k in range(30)]
    with pytest.raises(ValueError):
        RendezvousBatch.build([params[0], params[1].__class__(
            **{**params[1].__dict__, "alpha": 2.0})], [0, 1])
    with pytest.raises(KeyError):
        law.memory(30)

