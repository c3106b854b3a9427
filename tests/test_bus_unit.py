"""Keys, codec and the world's command inbox, without a bus."""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tether_bus import keys
from tether_bus.agentwire import command_message, reading_from, sensor_message
from tether_bus.codec import decode, pack
from tether_core.controllers import Command
from tether_core.errors import WireError
from tether_core.reading import SensorReading
from tether_schemas.wire import CommandMsg, SensorMsg
from tether_world.inbox import CommandInbox

RUN = "demo-0001"
finite = st.floats(allow_nan=False, allow_infinity=False)
# A wait that "returns at once" must end within AT_ONCE s, far below the 30 s deadline it
# is given and far above the scheduling delays of a loaded 2-core machine.
AT_ONCE = 5.0


def timed_wait(inbox: CommandInbox, timeout: float, then: Any = None,
               after: float = 0.0) -> tuple[dict[int, Command], float]:
    """``inbox.wait(timeout)`` in a thread: what it returned and how long it took; with
    ``then``, call it ``after`` s into the wait (from this thread). Fails if the wait
    has not ended AT_ONCE s after it should have (a wait that never ends)."""
    out: dict[str, Any] = {}
    started = threading.Event()

    def waiter() -> None:
        start = time.monotonic()
        started.set()
        out["got"] = inbox.wait(timeout)
        out["took"] = time.monotonic() - start

    thread = threading.Thread(target=waiter, daemon=True)
    thread.start()
    if then is not None:
        started.wait()
        time.sleep(after)  # so ``then`` comes at least ``after`` s after the wait began
        then()
    thread.join(timeout + AT_ONCE)
    assert not thread.is_alive(), f"wait({timeout:g}) still waiting after {timeout + AT_ONCE:g} s"
    return out["got"], out["took"]


def test_keys_follow_the_design() -> None:
    assert keys.sensor(RUN, "a1") == "tether/demo-0001/agents/a1/sensor"
    assert keys.command(RUN, "a1") == "tether/demo-0001/agents/a1/command"
    assert keys.state(RUN) == "tether/demo-0001/world/state"
    assert keys.events(RUN) == "tether/demo-0001/world/events"
    assert keys.alive(RUN, "agent", "a1") == "tether/demo-0001/alive/agent/a1"
    assert keys.agent_of(RUN, keys.command(RUN, "a1"), "command") == "a1"
    assert keys.agent_of(RUN, "tether/other/agents/a1/command", "command") is None
    assert keys.agent_of(RUN, "tether/demo-0001/agents/a/b/command", "command") is None
    assert keys.parse_alive(RUN, keys.alive(RUN, "world", "world")) == ("world", "world")
    with pytest.raises(ValueError, match="unknown role"):
        keys.alive(RUN, "nobody", "x")


@given(st.lists(st.tuples(finite, finite), max_size=8), finite, finite, st.integers(0, 10**6))
def test_sensor_round_trip_is_exact(rel: list[tuple[float, float]], heading: float, t: float,
                                    tick: int) -> None:
    reading = SensorReading(
        tick=tick, t=t, neighbor_ids=tuple(f"a{k}" for k in range(len(rel))),
        neighbor_rel=[list(r) for r in rel], neighbor_heading=[heading] * len(rel),
        obstacle_rel=[[1e-300, -0.1]], boundary=[math.pi, 1 / 3], heading=heading,
        position=[0.1, 0.2],
    )
    back = reading_from(decode(pack(sensor_message(reading)), SensorMsg))
    assert [list(r) for r in back.neighbor_rel] == [list(r) for r in rel]
    assert list(back.boundary) == [math.pi, 1 / 3] and back.t == t and back.heading == heading


@pytest.mark.parametrize("payload", [b"", b"\xc1\xc1", b"\x93\x01\x02", pack({"kind": "x"}),
                                     pack({"kind": "command", "tick": 1, "control": [1.0],
                                           "phi": 0.0})])
def test_garbage_is_a_wire_error(payload: bytes) -> None:
    with pytest.raises(WireError):
        decode(payload, CommandMsg)


def test_nan_commands_are_rejected() -> None:
    raw = pack({"kind": "command", "tick": 0, "control": [float("nan"), 0.0], "phi": 0.0})
    with pytest.raises(WireError, match="finite"):
        decode(raw, CommandMsg)


def command(tick: int, u: float = 0.5) -> bytes:
    return pack(command_message(Command(tick, (u, -u), 0.25)))


def test_inbox_accepts_each_agents_first_command_for_the_tick() -> None:
    inbox = CommandInbox(RUN, ("a0", "a1"))
    inbox.open(3)
    inbox.offer(keys.command(RUN, "a0"), command(3))
    inbox.offer(keys.command(RUN, "a0"), command(3, 9.0))  # duplicate
    inbox.offer(keys.command(RUN, "a1"), command(2))  # stale
    inbox.offer(keys.command(RUN, "a1"), command(4))  # future
    inbox.offer(keys.command(RUN, "zz"), command(3))  # not an agent of the run
    inbox.offer(keys.command(RUN, "a1"), b"\xff\x00garbage")
    got = inbox.wait(0.0)
    assert list(got) == [0] and got[0].control == (0.5, -0.5)
    inbox.offer(keys.command(RUN, "a1"), command(3))
    got, took = timed_wait(inbox, 30.0)
    assert sorted(got) == [0, 1] and took < AT_ONCE  # every command in: no wait
    drops = {(reason, count) for _, reason, count in inbox.take_drops()}
    assert drops == {("duplicate", 1), ("stale_tick", 1), ("future_tick", 1),
                     ("unknown_agent", 1), ("malformed", 1)}
    assert inbox.dropped_total == 5 and inbox.take_drops() == []


def test_inbox_wait_returns_on_stop() -> None:
    inbox = CommandInbox(RUN, ("a0",))
    inbox.open(0)
    inbox.request_stop("because")
    got, took = timed_wait(inbox, 30.0)
    assert got == {} and inbox.stop_reason == "because" and took < AT_ONCE
    # A stop asked while the world waits ends the wait then, not at the deadline.
    inbox = CommandInbox(RUN, ("a0",))
    inbox.open(0)
    got, took = timed_wait(inbox, 30.0, then=lambda: inbox.request_stop("later"), after=0.3)
    assert got == {} and inbox.stop_reason == "later"
    assert 0.3 <= took < 0.3 + AT_ONCE


def test_inbox_does_not_wait_for_a_dead_agent() -> None:
    inbox = CommandInbox(RUN, ("a0", "a1"))
    inbox.open(0)
    inbox.offer(keys.command(RUN, "a0"), command(0))
    inbox.set_alive("a1", False)
    got, took = timed_wait(inbox, 30.0)
    assert list(got) == [0] and took < AT_ONCE  # returns at once, not after 30 s
    assert inbox.dead() == {1}
    inbox.set_alive("a1", True)
    inbox.open(1)
    inbox.offer(keys.command(RUN, "a0"), command(1))
    got, took = timed_wait(inbox, 0.3)
    assert list(got) == [0]  # a1 is alive again: waited for, until the deadline
    assert 0.3 <= took < 0.3 + AT_ONCE
    # An agent that dies while the world waits for it ends the wait then.
    inbox.open(2)
    inbox.offer(keys.command(RUN, "a0"), command(2))
    got, took = timed_wait(inbox, 30.0, then=lambda: inbox.set_alive("a1", False), after=0.3)
    assert list(got) == [0] and 0.3 <= took < 0.3 + AT_ONCE


def test_the_tick_of_a_state_is_read_from_its_first_entries() -> None:
    from tether_bus.codec import pack, tick_of_state

    links = [[i, i + 1] for i in range(5000)]  # a state of a large run with messages
    assert tick_of_state(pack({"kind": "state", "tick": 42, "t": 4.2, "links": links})) == 42
    assert tick_of_state(pack({"tick": 7, "kind": "state"})) == 7
    assert tick_of_state(pack({"t": 0.1, "links": links, "kind": "state", "tick": 9})) == 9
    for bad in ({"kind": "event", "tick": 3}, {"kind": "state", "tick": -1},
                {"kind": "state", "tick": True}, {"kind": "state"}, [1, 2]):
        assert tick_of_state(pack(bad)) is None
    assert tick_of_state(b"\xc1 not msgpack") is None
