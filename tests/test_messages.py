"""Neighbour messages in process: a message sent at tick k reaches exactly the agents
within comm_radius of its sender at state k, in their readings of state k+1 (checked
against ranges computed here from trajectory.npz); loss, delay and partitions follow the
fault plan, seeded; bad messages and bad `network:` values are refused as the issue says.
The distributed runs of the same scenarios: tests/test_e2e_messages.py."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import tether
from runkit import ROOT
from runkit import tether as tether_cli
from scenkit import paper
from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import parse_scenario
from tether_world.messagelog import read_messages
from tether_world.rundir import RunDirectory


@pytest.fixture(autouse=True)
def _kit_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(ROOT / "tests"))
    monkeypatch.setenv("PYTHONPATH", str(ROOT / "tests"))


def chatty(duration: float = 3.0, **network: Any) -> dict[str, Any]:
    """The UF scenario's agents, every one of them a controllerkit.Chatter."""
    doc = paper("uf_formation", duration)
    doc["task"] = {"kind": "free", "controller": {"use": "controllerkit:Chatter"}}
    if network:
        doc["network"] = network
    return doc


def run(doc: dict[str, Any], path: Path) -> tuple[dict[str, Any], Path]:
    _, outcome = run_inprocess(parse_scenario(doc), RunDirectory.create(path))
    return outcome.metrics, path


def in_range(pose: np.ndarray, radius: float) -> set[tuple[int, int]]:
    """(recipient, sender) pairs within ``radius``, by the sensor's formula."""
    out = set()
    for i in range(len(pose)):
        for j in range(len(pose)):
            x, y = pose[j, 0] - pose[i, 0], pose[j, 1] - pose[i, 1]
            if i != j and math.sqrt(x * x + y * y) <= radius:
                out.add((i, j))
    return out


@pytest.mark.parametrize("radius", [None, 1.2, 3.0])
def test_a_message_reaches_exactly_the_agents_in_range_one_tick_later(
        tmp_path: Path, radius: float | None) -> None:
    doc = chatty(**({} if radius is None else {"comm_radius": radius}))
    metrics, out = run(doc, tmp_path)
    pose = np.load(out / "trajectory.npz")["pose"]
    recorded = read_messages(out)
    reach = radius or doc["world"]["sensing_radius"]
    ticks = len(pose) - 1
    assert sorted(recorded.sent) == list(range(ticks))  # every agent, every tick
    for k in range(ticks - 1):  # sent at k, delivered into the readings of k + 1
        mail = recorded.mail(k + 1)
        got = set(zip(mail.recipient.tolist(), mail.sender.tolist(), strict=True))
        assert got == in_range(pose[k], reach), k
        assert set(mail.sent_tick.tolist()) == {k}
        from tether_bus.codec import unpack_message

        assert all(unpack_message(p)["tick"] == k for p in mail.payloads)
    assert metrics["messages"]["sent"] == 20 * ticks
    assert metrics["messages"]["delivered"] == sum(len(recorded.mail(k)) for k in
                                                   range(ticks + 1))
    series = np.load(out / "metrics.npz")
    assert series["messages_sent"][1] == 20 and series["messages_sent"][0] == 0
    assert series["messages_delivered"][1] == len(in_range(pose[0], reach))


def test_the_readings_hold_the_messages_by_sender_in_agent_order() -> None:
    from tether_agent.api import Reading
    from tether_bus.codec import pack
    from tether_core.reading import SensorReading

    r = Reading.of(SensorReading(tick=1, t=0.1, neighbor_ids=(), neighbor_rel=[],
                                 neighbor_heading=[], obstacle_rel=[], boundary=[1.0, 0.0],
                                 heading=0.0, messages={"a1": pack([1, 2]), "a3": pack("x")}))
    assert list(r.messages) == ["a1", "a3"] and r.messages["a1"] == [1, 2]
    with pytest.raises(TypeError):
        r.messages["a2"] = 0  # type: ignore[index]  # read-only


def lossy(**fault: Any) -> dict[str, Any]:
    doc = chatty(4.0)
    doc["faults"] = [{"kind": "drop_messages", "channel": "neighbour", "probability": 0.3,
                      "from": 1.0, "to": 3.0, **fault}]
    return doc


def test_loss_drops_each_link_with_its_probability_seeded(tmp_path: Path) -> None:
    clean, _ = run(chatty(4.0), tmp_path / "clean")
    lost, out = run(lossy(), tmp_path / "lossy")
    again, _ = run(lossy(), tmp_path / "again")
    dropped = lost["messages"]["dropped"]["lost"]
    window = sum(len(read_messages(tmp_path / "clean").mail(k)) for k in range(11, 31))
    assert 0.2 < dropped / window < 0.4  # 30 % of the links sent in the window
    assert again["messages"] == lost["messages"]  # the same draws: seeded
    pose = np.load(out / "trajectory.npz")["pose"]
    assert pose.tobytes() == np.load(tmp_path / "again" / "trajectory.npz")["pose"].tobytes()
    assert clean["messages"]["delivered"] > lost["messages"]["delivered"]


def test_loss_of_one_recipient_only(tmp_path: Path) -> None:
    metrics, out = run(lossy(agent="u3", probability=1.0), tmp_path)
    recorded = read_messages(out)
    for k in range(10, 30):  # sent at t in [1, 3): delivered at k + 1
        assert 3 not in recorded.mail(k + 1).recipient.tolist()
    assert 3 in recorded.mail(5).recipient.tolist()
    assert metrics["messages"]["dropped"]["lost"] > 0


def test_delay_and_partition_of_messages(tmp_path: Path) -> None:
    doc = chatty(4.0)
    doc["faults"] = [
        {"kind": "delay", "channel": "neighbour", "agent": "u1", "ticks": 3,
         "from": 1.0, "to": 2.0},
        {"kind": "partition", "agents": ["u5"], "from": 2.5, "to": 3.0}]
    metrics, out = run(doc, tmp_path)
    recorded = read_messages(out)
    for k in range(14, 21):  # sent at 10..19 (t in [1, 2)) arrive 3 ticks late, alone
        mail = recorded.mail(k)
        at = mail.recipient == 1
        assert at.any() and set(mail.sent_tick[at].tolist()) == {k - 4}, k
    assert not (recorded.mail(12).recipient == 1).any()  # the gap the delay opens
    for k in range(25, 30):  # sent while u5 is cut off: nothing to or from it
        mail = recorded.mail(k + 1)
        assert 5 not in mail.recipient.tolist() and 5 not in mail.sender.tolist()
    assert metrics["messages"]["dropped"]["partition"] > 0
    assert metrics["messages"]["dropped"]["superseded"] > 0  # the delay's end


def test_a_recipient_without_a_reading_loses_its_messages(tmp_path: Path) -> None:
    doc = chatty(2.0)
    doc["faults"] = [{"kind": "drop_messages", "agent": "u2", "channel": "sensor",
                      "probability": 1.0, "from": 1.0, "to": 1.5}]
    metrics, out = run(doc, tmp_path)
    for k in range(10, 15):
        assert 2 not in read_messages(out).mail(k).recipient.tolist()
    assert metrics["messages"]["dropped"]["no_reading"] > 0


class TooBig(tether.Controller):
    """The paper-free consensus with a message too large or not a msgpack value."""

    def step(self, reading: tether.Reading) -> tether.Command:
        bad: Any = {"numpy": np.float32(1.0)} if reading.tick % 2 else "x" * 300
        return tether.Command(control=(0.1, 0.0), message=bad)


def test_a_bad_message_is_an_event_and_the_command_still_applies(tmp_path: Path) -> None:
    doc = chatty(1.0)
    doc["task"]["controller"] = {"use": "test_messages:TooBig"}
    metrics, out = run(doc, tmp_path)
    pose = np.load(out / "trajectory.npz")["pose"]
    assert np.allclose(pose[-1, :, 0] - pose[0, :, 0], 0.1)  # 0.1 m/s for 1 s: applied
    events = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    errors = [e for e in events if e["kind"] == "message_error"]
    assert metrics["message_errors"] == 200 and metrics["messages"]["sent"] == 0
    assert metrics["messages"]["dropped"]["invalid"] == 200
    assert 0 < len(errors) <= 10 * 20  # bounded: when an agent's error text changes
    texts = {e["error"] for e in errors}
    assert any("more than network.max_message_bytes 256" in t for t in texts)
    assert any("not a msgpack value" in t and "float()" in t for t in texts)
    assert {e["agent"] for e in errors} == {a["id"] for a in doc["agents"]}
    assert not (out / "messages.log").exists()


@pytest.mark.parametrize(("network", "faults", "path"), [
    ({"comm_radius": -1.0}, [], "network.comm_radius"),
    ({"comm_radius": "far"}, [], "network.comm_radius"),
    ({"max_message_bytes": 0}, [], "network.max_message_bytes"),
    ({"max_message_bytes": 1.5}, [], "network.max_message_bytes"),
    ({"range": 2.0}, [], "network.range"),
    ({}, [{"kind": "drop_messages", "channel": "sensor", "probability": 0.1,
           "from": 0, "to": 1}], "faults[0]"),
    ({}, [{"kind": "drop_messages", "channel": "radio", "agent": "u0", "probability": 0.1,
           "from": 0, "to": 1}], "faults[0].channel"),
    ({}, [{"kind": "delay", "channel": "neighbour", "agent": "nobody", "ticks": 2,
           "from": 0, "to": 1}], "faults[0].agent"),
])
def test_bad_network_input_exits_2_naming_the_path(
        tmp_path: Path, network: dict[str, Any], faults: list[Any], path: str) -> None:
    doc = chatty(1.0)
    doc["network"] = network
    doc["faults"] = faults
    (tmp_path / "s.json").write_text(json.dumps(doc))
    done = tether_cli("validate", str(tmp_path / "s.json"))
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert f"{tmp_path / 's.json'}: {path}" in done.stderr, done.stderr


def test_a_message_holds_what_msgpack_carries() -> None:
    from tether_bus.codec import pack_message, unpack_message

    value = {"a": [1, 2.5, None, True, "x", b"\x00"], "b": {"c": -3}}
    assert unpack_message(pack_message(value, 256)) == value
    assert unpack_message(pack_message((1, 2), 256)) == [1, 2]  # a tuple arrives a list
    for bad, why in (({1: 2}, "key is not a string"), ({1, 2}, "not a msgpack value"),
                     (object(), "not a msgpack value"), (2**70, "not a msgpack value"),
                     ("y" * 300, "more than")):
        with pytest.raises(ValueError, match=why):
            pack_message(bad, 256)


def test_no_messages_no_log_and_zero_counts(tmp_path: Path) -> None:
    doc = copy.deepcopy(paper("uf_formation", 1.0))
    metrics, out = run(doc, tmp_path)
    assert metrics["messages"] == {"sent": 0, "delivered": 0, "dropped": {}}
    assert not (out / "messages.log").exists()
    assert not np.load(out / "metrics.npz")["messages_sent"].any()


def test_replay_feeds_the_recorded_messages(tmp_path: Path) -> None:
    """The Chatter's drift depends on the messages it reads: replaying it identically needs
    them; a controller that sends other messages is a difference."""
    _, out = run(chatty(2.0), tmp_path / "run")
    same = tether_cli("replay", str(out), "--agent", "u3,u7")
    assert same.returncode == 0 and same.stdout.count("compared, identical") == 2, same.stdout
    other = tether_cli("replay", str(out), "--agent", "u3", "--params", '{"size": 3}')
    assert other.returncode == 1 and "message {" in other.stdout, other.stdout


def test_network_parameters_are_campaign_grid_paths() -> None:
    from tether_campaign.grid import cells, check_cells

    doc = chatty(1.0)
    grid = {"network.comm_radius": [1.0, 3.0], "network.max_message_bytes": [64, 128],
            "faults[0].probability": [0.0, 0.5]}
    doc["faults"] = [{"kind": "drop_messages", "channel": "neighbour", "probability": 0.1,
                      "from": 0.0, "to": 1.0}]
    all_cells = cells(grid)
    docs, problems = check_cells(doc, all_cells, 0, "c.yaml")
    assert not problems and len(docs) == 8
    assert {d["network"]["comm_radius"] for d in docs} == {1.0, 3.0}
    _, problems = check_cells(doc, cells({"network.comm_radius": [-1.0]}), 0, "c.yaml")
    assert problems and "network.comm_radius" in problems[0]


def test_the_state_the_world_publishes_names_the_links_of_its_readings() -> None:
    from tether_orchestrator.inprocess import LocalAgents
    from tether_schemas.wire import StateMsg
    from tether_world.lockstep import LockStep
    from tether_world.service import state_message
    from tether_world.simulation import Simulation

    scenario = parse_scenario(chatty(1.0))
    sim = Simulation(scenario)
    published: list[dict[str, Any]] = []
    lockstep = LockStep(sim, LocalAgents(scenario), lambda e: None,
                        on_state=lambda s: published.append(state_message(s)))
    lockstep.run()
    assert "links" not in published[0]  # state 0: nobody has said anything yet
    pose = sim.trajectory()["pose"]
    for k in range(1, len(published) - 1):
        state = StateMsg.model_validate(published[k])
        assert {(r, s) for s, r in state.links} == in_range(pose[k - 1], 2.0), k
