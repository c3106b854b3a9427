"""The per-host wire mode: one message each way per agent host and tick, same results."""

from __future__ import annotations

import copy
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from runkit import assert_same_trajectory, run_document, tether
from tether_bus.codec import decode, pack
from tether_bus.hostwire import batch_from, commands_from, host_command_message, host_sensor_message
from tether_core.errors import WireError
from tether_core.reading import BatchReading
from tether_schemas.loading import parse_scenario
from tether_schemas.wire import HostCommandMsg, HostSensorMsg
from tether_world.inbox import CommandInbox
from tether_world.simulation import Simulation

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
from scenarios import formation, rendezvous
from test_faults import FAULTS, faulty

BATCH_ARRAYS = ("agents", "starts", "neighbor", "neighbor_rel", "neighbor_heading",
                "obstacle_starts", "obstacle_rel", "boundary", "heading", "informed", "position")


def test_host_messages_round_trip_exactly() -> None:
    sim = Simulation(parse_scenario(rendezvous(30)))
    batch = sim.read_batch().rows(7, 19)
    back = batch_from(decode(pack(host_sensor_message(batch)), HostSensorMsg), 30)
    for name in BATCH_ARRAYS:
        assert np.array_equal(getattr(back, name), getattr(batch, name)), name
        assert getattr(back, name).tobytes() == getattr(batch, name).tobytes(), name
    control = np.random.default_rng(0).normal(size=(12, 2))
    msg = decode(pack(host_command_message(4, batch.agents, control, np.ones(12))),
                 HostCommandMsg)
    agents, got, _ = commands_from(msg)
    assert got.tobytes() == control.tobytes() and list(agents) == list(range(7, 19))


@given(st.binary(max_size=64), st.sampled_from(["agents", "starts", "neighbor_rel",
                                                "boundary", "informed", "position"]))
def test_a_damaged_host_message_is_a_wire_error(junk: bytes, field: str) -> None:
    sim = Simulation(parse_scenario(formation(12)))
    original = sim.read_batch().rows(0, 6)
    message = host_sensor_message(original)
    message[field] = junk
    try:
        batch = batch_from(decode(pack(message), HostSensorMsg), 12)
    except WireError:
        return
    assert_consistent(batch, 12)  # only a consistent batch gets through...
    for name in BATCH_ARRAYS:  # ...and only the damaged field differs
        if name != field:
            assert getattr(batch, name).tobytes() == getattr(original, name).tobytes(), name


def assert_consistent(batch: BatchReading, n_agents: int) -> None:
    """A batch any host could act on: ascending agent indices of the scenario, row
    offsets that partition the neighbour and obstacle rows, every array of its shape,
    neighbours of the scenario, every float finite."""
    n = len(batch.agents)
    assert np.all(np.diff(batch.agents) > 0) and np.all((batch.agents >= 0)
                                                        & (batch.agents < n_agents))
    for starts, rows in ((batch.starts, len(batch.neighbor)),
                         (batch.obstacle_starts, len(batch.obstacle_rel))):
        assert starts.shape == (n + 1,) and starts[0] == 0 and starts[-1] == rows
        assert np.all(np.diff(starts) >= 0)
    assert np.all((batch.neighbor >= 0) & (batch.neighbor < n_agents))
    e, m = len(batch.neighbor), len(batch.obstacle_rel)
    shapes = {"neighbor_rel": (e, 2), "neighbor_heading": (e,), "obstacle_rel": (m, 2),
              "boundary": (n, 2), "heading": (n,), "informed": (n,), "position": (n, 2)}
    for name, shape in shapes.items():
        value = getattr(batch, name)
        assert value.shape == shape, (name, value.shape)
        assert name == "informed" or np.all(np.isfinite(value)), name


def test_a_consistent_batch_is_told_from_an_inconsistent_one() -> None:
    """assert_consistent can fail: it refuses each kind of inconsistency."""
    good = Simulation(parse_scenario(formation(12))).read_batch().rows(0, 6)
    assert_consistent(good, 12)
    bad = [{"agents": good.agents[::-1]}, {"agents": good.agents + 12},
           {"starts": good.starts[:-1]}, {"obstacle_starts": good.obstacle_starts + 1},
           {"neighbor": good.neighbor + 12}, {"boundary": good.boundary[:-1]},
           {"heading": np.full(6, np.nan)}, {"informed": good.informed[:-1]}]
    for change in bad:
        with pytest.raises(AssertionError):
            assert_consistent(dataclasses.replace(good, **change), 12)


def test_the_world_takes_a_host_command_only_for_its_own_agents() -> None:
    ids = tuple(f"a{k}" for k in range(8))
    inbox = CommandInbox("r", ids, {"h0": {0, 1, 2, 3}, "h1": {4, 5, 6, 7}})
    inbox.open(3)
    good = pack(host_command_message(3, np.arange(4), np.zeros((4, 2)), np.zeros(4)))
    foreign = pack(host_command_message(3, np.arange(4, 8), np.zeros((4, 2)), np.zeros(4)))
    nan = pack(host_command_message(3, np.arange(4, 8), np.full((4, 2), np.nan), np.zeros(4)))
    inbox.offer_host("tether/r/hosts/h1/command", foreign[:-3])  # torn
    inbox.offer_host("tether/r/hosts/h0/command", foreign)  # h0 speaking for h1's agents
    inbox.offer_host("tether/r/hosts/h1/command", nan)
    inbox.offer_host("tether/r/hosts/h9/command", good)
    inbox.offer_host("tether/r/hosts/h0/command", good)
    inbox.offer_host("tether/r/hosts/h0/command", good)  # again: duplicates
    got = inbox.wait(0.01)
    assert sorted(got) == [0, 1, 2, 3]
    drops = {reason: count for _, reason, count in inbox.take_drops()}
    assert drops == {"malformed": 2, "not_its_agent": 1, "unknown_host": 1, "duplicate": 4}


@pytest.mark.e2e
# Hosts of 24 rendezvous robots (SMALL_BATCH) run the batch law, as the in-process run does.
@pytest.mark.parametrize("task,n,per", [("formation", 40, 10), ("rendezvous", 48, 24)])
def test_per_host_equals_inprocess(tmp_path: Path, task: str, n: int, per: int) -> None:
    doc = (formation if task == "formation" else rendezvous)(n, duration=3.0)
    out = run_document(doc, tmp_path, "--agents-per-process", str(per), "--wire", "per-host",
                       "--no-recorder", timeout=180)
    assert_same_trajectory(out, doc)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["missed_deadlines"] == 0 and metrics["commands_dropped"] == 0


@pytest.mark.e2e
def test_per_host_with_faults_and_noise_equals_inprocess(tmp_path: Path) -> None:
    """Drops, a delay, a partition and noise: the world cuts each host's message to the
    agents that get a reading, and the result is the in-process run's."""
    doc = faulty()
    assert doc["faults"] == FAULTS
    out = run_document(doc, tmp_path, "--agents-per-process", "3", "--wire", "per-host",
                       "--no-recorder", timeout=180)
    assert_same_trajectory(out, doc)
    assert json.loads((out / "metrics.json").read_text())["missed_deadlines"] == 0


@pytest.mark.e2e
def test_per_host_survives_a_killed_host(tmp_path: Path) -> None:
    doc = copy.deepcopy(formation(20, duration=6.0))
    doc["faults"] = [{"kind": "kill_agent", "agent": "a7", "at": 1.0}]
    doc["time"]["realtime"] = 2.0  # 3 s of wall time: the restart (0.5 s back-off) fits
    out = run_document(doc, tmp_path, "--agents-per-process", "5", "--wire", "per-host",
                       "--no-recorder", timeout=180, restarts=1)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["ticks"] == 60 and metrics["status"] == "completed"
    kinds = [json.loads(x)["kind"] for x in (out / "events.jsonl").read_text().splitlines()]
    assert "agent_restarted" in kinds and "agent_alive" in kinds


def test_per_host_is_refused_in_process(tmp_path: Path) -> None:
    path = tmp_path / "s.json"
    path.write_text(json.dumps(formation(4)))
    result = tether("run", str(path), "--inprocess", "--wire", "per-host", "--out",
                    str(tmp_path / "run"))
    assert result.returncode == 2 and "--wire per-host" in result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "run").exists()


@pytest.mark.e2e
@pytest.mark.slow
def test_a_thousand_agents_per_host_equal_inprocess(tmp_path: Path) -> None:
    """At scale too (the benchmark suite checks every size it runs, up to 10,000)."""
    doc = formation(1000, duration=1.0)
    out = run_document(doc, tmp_path, "--agents-per-process", "250", "--wire", "per-host",
                       "--no-recorder", timeout=300)
    assert_same_trajectory(out, doc)
