"""The world's history (tether_world.history) and the recorder's reading of it
(tether_recorder.catchup): chunks, caps, torn tails, and the exact states back."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from proctools import wait_until
from tether_agent.team import Team
from tether_bus import keys
from tether_bus.codec import decode, pack
from tether_bus.config import ZenohOptions, open_session
from tether_core.errors import WireError
from tether_core.metrics import SERIES
from tether_orchestrator.starters import free_port
from tether_recorder.catchup import HistoryClient, events_of, states_of
from tether_schemas.history import HistoryMsg
from tether_schemas.loading import parse_scenario
from tether_schemas.wire import StateMsg
from tether_world.history import History, Request, parse_request
from tether_world.rundir import RunDirectory
from tether_world.service import state_message
from tether_world.simulation import Simulation
from tether_world.ticklog import LOG_NAME, record_size

N = 4


def scenario():  # type: ignore[no-untyped-def]
    return parse_scenario({
        "name": "hist",
        "time": {"dt": 0.1, "duration": 3.0},
        "world": {"workspace_radius": 5.0, "sensing_radius": 2.0},
        "task": {"kind": "rendezvous", "informed": ["r0"]},
        "agents": [{"id": f"r{k}", "dynamics": "unicycle", "start": [0.5 * k, 0.1 * k, 0.3]}
                   for k in range(N)],
    })


def live_run(path: Path, ticks: int) -> tuple[Simulation, list[dict[str, Any]], RunDirectory]:
    """A world that got to ``ticks``: its tick log and events on disk, and every state
    message it published."""
    s = scenario()
    run = RunDirectory.create(path)
    run.write_scenario(s)
    sim = Simulation(s)
    team = Team(s, range(sim.n))
    published = [state_message(sim)]
    run.log_state(sim)
    run.event({"tick": 0, "t": 0.0, "kind": "run_start", "run_id": "hist-1"})
    for _ in range(ticks):
        commands = [team.answer_one(k, r) for k, r in enumerate(sim.readings())]
        sim.step(np.array([c.control for c in commands]), np.array([c.phi for c in commands]))
        run.log_state(sim)
        published.append(state_message(sim))
        run.event({"tick": sim.tick, "t": sim.t, "kind": "edge_break", "agents": ["r0", "r1"]})
    return sim, published, run


def replies(history: History, request: Request) -> list[HistoryMsg]:
    """What a querier gets: every reply through the codec, as on the wire."""
    return [decode(pack(m), HistoryMsg) for m in history.answer(request)]


def test_parameters() -> None:
    assert parse_request({"from": "3", "to": "9"}) == Request(3, 9)
    assert parse_request({}) == Request(0, None)
    assert parse_request({"events": "120"}) == Request(events=120)
    with pytest.raises(ValueError, match="from='x' is not an integer"):
        parse_request({"from": "x"})
    with pytest.raises(ValueError, match="to=-1 is negative"):
        parse_request({"to": "-1"})


def test_states_come_back_exactly_as_published_in_chunks(tmp_path: Path) -> None:
    _, published, _ = live_run(tmp_path, 12)
    size = record_size(N, len(SERIES))
    history = History(tmp_path, "k", chunk_bytes=5 * size, page_bytes=100 * size)
    got = replies(history, Request(0, None))
    assert [(m.first, m.count) for m in got] == [(0, 5), (5, 5), (10, 3)]
    assert all(m.latest == 12 and not m.more for m in got)
    ids = [f"r{k}" for k in range(N)]
    states = [s for m in got for s in states_of(m, ids)]
    for state, sent in zip(states, published, strict=True):
        live = decode(pack(sent), StateMsg) if sent["tick"] else None
        assert state.tick == sent["tick"] and state.t == sent["t"]
        assert state.pose == [list(p) for p in sent["pose"]]
        assert state.phi == sent["phi"] and state.control == sent["control"]
        assert state.metrics == sent["metrics"]
        if live is not None:  # the same numbers as the live path's validated message
            assert [list(p) for p in live.pose] == state.pose


def test_a_query_is_capped_and_says_more(tmp_path: Path) -> None:
    live_run(tmp_path, 12)
    size = record_size(N, len(SERIES))
    history = History(tmp_path, "k", chunk_bytes=2 * size, page_bytes=4 * size)
    got = replies(history, Request(3, 11))
    assert [(m.first, m.count, m.more) for m in got] == [(3, 2, False), (5, 2, True)]
    assert replies(history, Request(11, 11))[0].first == 11
    beyond = replies(history, Request(20, None))
    assert [(m.count, m.latest) for m in beyond] == [(0, 12)]


def test_a_torn_last_record_waits(tmp_path: Path) -> None:
    live_run(tmp_path, 5)
    with (tmp_path / LOG_NAME).open("ab") as f:
        f.write(b"\x01" * 17)  # the world is writing tick 6
    got = replies(History(tmp_path, "k"), Request(0, None))
    assert got[-1].latest == 5 and sum(m.count for m in got) == 6


def test_no_log_yet_and_a_finished_run(tmp_path: Path) -> None:
    empty = replies(History(tmp_path, "k"), Request(0, None))
    assert [(m.count, m.latest) for m in empty] == [(0, -1)]
    sim, published, run = live_run(tmp_path, 7)
    run.write_arrays(sim.trajectory(), sim.series.arrays() | {"t": sim.trajectory()["t"]})
    assert not (tmp_path / LOG_NAME).exists()  # the moment before the world exits
    got = replies(History(tmp_path, "k"), Request(0, None))
    states = [s for m in got for s in states_of(m, [f"r{k}" for k in range(N)])]
    assert [s.tick for s in states] == list(range(8))
    assert states[-1].pose == [list(p) for p in published[-1]["pose"]]
    assert states[0].phi == [] and states[3].phi == published[3]["phi"]


def test_events_by_offset_without_a_torn_line(tmp_path: Path) -> None:
    live_run(tmp_path, 6)
    with (tmp_path / "events.jsonl").open("a") as f:
        f.write('{"kind": "edge_restore", "ti')  # the world is writing it
    history = History(tmp_path, "k", chunk_bytes=300)
    offset, kinds, pages = 0, [], 0
    while True:
        (page,) = replies(history, Request(events=offset))
        kinds += [e.kind for e in events_of([page])]
        offset, pages = page.events_next, pages + 1
        if not page.more:
            break
    assert kinds == ["run_start"] + ["edge_break"] * 6 and pages > 1
    assert all("wall" not in (e.model_extra or {}) for e in events_of([page]))
    assert (tmp_path / "events.jsonl").read_bytes()[offset:].startswith(b'{"kind": "edge_re')


def test_a_reply_whose_sizes_do_not_add_up_is_refused() -> None:
    bad = {"kind": "history", "latest": 0, "first": 0, "count": 1, "agents": 2, "t": [0.0],
           "pose": b"\0" * 8, "control": b"", "phi": b""}
    with pytest.raises(WireError, match="pose has 8 bytes"):
        decode(pack(bad), HistoryMsg)


def test_over_zenoh_every_chunk_arrives(tmp_path: Path) -> None:
    """A real queryable and querier: every chunk reaches the client (zenoh's default
    consolidation would keep one reply per key)."""
    live_run(tmp_path, 20)
    size = record_size(N, len(SERIES))
    key = keys.history("hist-1")
    history = History(tmp_path, key, chunk_bytes=3 * size)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with open_session(ZenohOptions(listen=(endpoint,))) as world, \
            open_session(ZenohOptions(connect=(endpoint,))) as recorder, \
            world.declare_queryable(key, history.on_query):
        client = HistoryClient(recorder, "hist-1", timeout=10.0)
        got: list[HistoryMsg] = []

        def answered() -> bool:
            got[:] = client.states(0) or []
            return bool(got)

        wait_until(answered, 10.0, "the queryable's declaration to reach the client")
        assert [m.first for m in got] == list(range(0, 21, 3))
        assert client.query({"from": "x"}) == [] and "not an integer" in client.errors[-1]
        events = client.events(0)
        assert events is not None and events[0].events[0].kind == "run_start"
    assert json.loads((tmp_path / "events.jsonl").read_text().splitlines()[0])["kind"] == (
        "run_start")
