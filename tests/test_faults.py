"""World-side faults and noise: they act, they are recorded, and both modes agree."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from runkit import assert_same_trajectory, run_document
from scenkit import paper
from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import parse_scenario
from tether_world.rundir import RunDirectory

FAULTS = [
    {"kind": "drop_messages", "agent": "r1", "channel": "sensor", "probability": 0.5,
     "from": 1.0, "to": 3.0},
    {"kind": "drop_messages", "agent": "r2", "channel": "command", "probability": 0.3,
     "from": 0.5, "to": 2.5},
    {"kind": "delay", "agent": "r3", "ticks": 4, "from": 1.0, "to": 2.0},
    {"kind": "partition", "agents": ["r4", "r5"], "from": 2.0, "to": 2.6},
]


def faulty(duration: float = 4.0) -> dict:  # type: ignore[type-arg]
    doc = paper("unicycle_rendezvous", duration)
    doc["faults"] = copy.deepcopy(FAULTS)
    doc["noise"] = {"range_std": 0.01, "bearing_std": 0.005}
    return doc


def events_of(path: Path) -> list[dict]:  # type: ignore[type-arg]
    return [json.loads(x) for x in (path / "events.jsonl").read_text().splitlines()]


def test_faults_act_and_are_recorded(tmp_path: Path) -> None:
    doc = faulty()
    sim, outcome = run_inprocess(parse_scenario(doc), RunDirectory.create(tmp_path))
    clean = copy.deepcopy(doc)
    clean["faults"], clean["noise"] = [], {}
    reference, _ = run_inprocess(parse_scenario(clean))
    assert sim.pose.tobytes() != reference.pose.tobytes()
    events = events_of(tmp_path)
    starts = [e for e in events if e["kind"] == "fault_start"]
    assert [e["fault"]["kind"] for e in starts] == [f["kind"] for f in
                                                   sorted(FAULTS, key=lambda f: f["from"])]
    lost = [e for e in events if e["kind"] == "command_lost"]
    assert {e["agent"] for e in lost} >= {"r1", "r2", "r4", "r5"}
    assert {e["cause"] for e in lost} == {"no_reading", "command_lost"}
    assert all(e["policy"] == "hold" for e in lost)
    # r4 and r5 are cut off for 6 ticks (2.0 <= t < 2.6), each
    assert sum(e["agent"] == "r4" for e in lost) == 6
    counts = outcome.metrics["faults"]
    assert counts["sensor_dropped"] > 0 and counts["command_dropped"] > 0


def test_the_same_seed_gives_the_same_faults() -> None:
    a, _ = run_inprocess(parse_scenario(faulty()))
    b, _ = run_inprocess(parse_scenario(faulty()))
    assert a.pose.tobytes() == b.pose.tobytes()
    other = faulty()
    other["seed"] = 2
    c, _ = run_inprocess(parse_scenario(other))
    assert c.pose.tobytes() != a.pose.tobytes()


@pytest.mark.e2e
@pytest.mark.parametrize("per_process", [1, 3])
def test_distributed_faults_equal_inprocess(tmp_path: Path, per_process: int) -> None:
    doc = faulty()
    out = run_document(doc, tmp_path, "--agents-per-process", str(per_process), timeout=180)
    assert_same_trajectory(out, doc)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["missed_deadlines"] == 0  # lost commands are known, never waited for
    assert metrics["wall_time_s"] < 30
