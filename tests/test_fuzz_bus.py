"""Hostile bus traffic, without a bus: the codec gives a valid message or a WireError,
valid messages come back bit for bit, and the world's inbox accepts exactly the
first valid command of each agent for the tick and counts every other sample.
"""

from __future__ import annotations

import json
import math
import struct
import threading
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from tether_bus import keys
from tether_bus.codec import MAX_PAYLOAD, decode, pack
from tether_bus.hostwire import batch_from, commands_from, host_sensor_message
from tether_core.errors import WireError
from tether_core.reading import BatchReading
from tether_schemas.wire import (
    CommandMsg,
    ControlMsg,
    EventMsg,
    HostCommandMsg,
    HostSensorMsg,
    SensorMsg,
    StateMsg,
)
from tether_world.inbox import CommandInbox

MODELS: list[type[BaseModel]] = [CommandMsg, SensorMsg, StateMsg, EventMsg, ControlMsg]
RUN = "fuzz-0001"
FIELDS = sorted({name for m in MODELS for name in m.model_fields})

floats = st.floats(width=64)  # NaN, inf, -0.0, subnormals
finite = st.floats(allow_nan=False, allow_infinity=False)
packable_ints = st.integers(-(2**63), 2**64 - 1)
scalars = (st.none() | st.booleans() | packable_ints | floats | st.text(max_size=10)
           | st.binary(max_size=10) | st.sampled_from(["command", "sensor", "state", "start",
                                                       "stop", "x"])
           | st.builds(msgpack.ExtType, st.integers(0, 127), st.binary(max_size=4))
           | st.builds(msgpack.Timestamp, st.integers(0, 2**32), st.integers(0, 999_999_999)))
structures = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=4)
    | st.dictionaries(st.sampled_from(FIELDS) | st.text(max_size=6) | st.binary(max_size=3)
                      | packable_ints, inner, max_size=6),
    max_leaves=25,
)


def check_decoded(payload: bytes, model: type[BaseModel]) -> BaseModel | None:
    """decode gives an instance of ``model`` that holds to its schema, or a WireError."""
    try:
        msg = decode(payload, model)
    except WireError as e:
        assert str(e).startswith(("not msgpack", "not a ", "payload of ")), e
        return None
    assert isinstance(msg, model)
    assert model.model_validate(msg.model_dump()) == msg or _has_nan(msg.model_dump())
    if isinstance(msg, CommandMsg):
        assert all(math.isfinite(v) for v in (*msg.control, msg.phi)) and 0 <= msg.tick <= 10**9
    if isinstance(msg, EventMsg):  # whatever a peer sends, events.jsonl can hold it
        json.dumps(msg.model_dump(), allow_nan=True)
    return msg


def _has_nan(value: object) -> bool:
    if isinstance(value, float):
        return math.isnan(value)
    if isinstance(value, dict):
        return any(_has_nan(v) for v in value.values())
    if isinstance(value, list | tuple):
        return any(_has_nan(v) for v in value)
    return False


@given(payload=st.binary(max_size=200), model=st.sampled_from(MODELS))
def test_any_bytes_are_a_message_or_a_wire_error(payload: bytes, model: type[BaseModel]) -> None:
    check_decoded(payload, model)


@settings(max_examples=300)
@given(data=structures, model=st.sampled_from(MODELS))
def test_any_msgpack_is_a_message_or_a_wire_error(data: object, model: type[BaseModel]) -> None:
    check_decoded(msgpack.packb(data, use_bin_type=True), model)


@pytest.mark.parametrize("payload", [
    b"\x91" * 5000 + b"\xc0",  # nesting msgpack refuses
    b"\x83\xa4kind\xa1x\xa4tick\x00\xa1d" + b"\x91" * 900 + b"\xc0",  # an event 900 deep
    b"\xdd\xff\xff\xff\xff",  # an array header claiming 4 billion items
    b"\xc7\x01\x05x",  # an extension type
    b"\x00" * (MAX_PAYLOAD + 1),
])
@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.__name__)
def test_pathological_payloads(payload: bytes, model: type[BaseModel]) -> None:
    assert check_decoded(payload, model) is None


# -- per-host messages (--wire per-host) ----------------------------------------------------

blobs = st.binary(max_size=48) | st.sampled_from(
    [struct.pack("<d", math.nan) * 2, struct.pack("<q", -1), struct.pack("<q", 2**62), b""])


@settings(max_examples=300)
@given(data=structures | st.fixed_dictionaries({}, optional={
    name: blobs | structures for name in HostSensorMsg.model_fields}).map(
    lambda d: {**d, "kind": "host_sensor", "tick": 1, "t": 0.1}))
def test_any_host_sensor_message_is_a_batch_or_a_wire_error(data: object) -> None:
    payload = msgpack.packb(data, use_bin_type=True)
    try:
        batch = batch_from(decode(payload, HostSensorMsg), 8)
    except WireError:
        return
    assert isinstance(batch, BatchReading) and len(batch.starts) == batch.n + 1


@settings(max_examples=300)
@given(data=structures | st.fixed_dictionaries({}, optional={
    name: blobs | structures for name in ("agents", "control", "phi", "tick")}).map(
    lambda d: {"kind": "host_command", "tick": 1, **d}))
def test_any_host_command_message_is_commands_or_a_wire_error(data: object) -> None:
    payload = msgpack.packb(data, use_bin_type=True)
    try:
        agents, control, phi = commands_from(decode(payload, HostCommandMsg))
    except WireError:
        return
    assert control.shape == (len(agents), 2) and phi.shape == (len(agents),)
    assert np.all(np.isfinite(control)) and np.all(np.isfinite(phi))


@given(field=st.sampled_from(["neighbor_rel", "neighbor_heading", "obstacle_rel", "boundary",
                              "heading", "position"]),
       bad=st.sampled_from([math.nan, math.inf, -math.inf]), at=st.integers(0, 100))
def test_a_host_reading_with_nan_is_a_wire_error(field: str, bad: float, at: int) -> None:
    """As a SensorMsg with NaN is: a NaN reading would poison a controller's memory."""
    batch = BatchReading(
        tick=2, t=0.2, agents=np.array([0, 1]), starts=np.array([0, 1, 2]),
        neighbor=np.array([1, 0]), neighbor_rel=np.ones((2, 2)), neighbor_heading=np.ones(2),
        obstacle_starts=np.array([0, 1, 1]), obstacle_rel=np.ones((1, 2)),
        boundary=np.ones((2, 2)), heading=np.zeros(2), informed=np.array([True, False]),
        position=np.zeros((2, 2)))
    values = getattr(batch, field).copy()
    values.flat[at % values.size] = bad
    message = host_sensor_message(batch)
    message[field] = values.astype("<f8").tobytes()
    assert batch_from(decode(pack(host_sensor_message(batch)), HostSensorMsg), 2).n == 2
    with pytest.raises(WireError, match="not finite"):
        batch_from(decode(pack(message), HostSensorMsg), 2)


# -- valid messages round-trip exactly ---------------------------------------------------

vec2 = st.tuples(finite, finite).map(list)
ticks = st.integers(0, 10**9)


@st.composite
def sensor_dicts(draw: st.DrawFn) -> dict[str, Any]:
    n = draw(st.integers(0, 5))
    return {"kind": "sensor", "tick": draw(ticks), "t": draw(finite),
            "neighbor_ids": draw(st.lists(st.text(max_size=6), min_size=n, max_size=n)),
            "neighbor_rel": draw(st.lists(vec2, min_size=n, max_size=n)),
            "neighbor_heading": draw(st.lists(finite, min_size=n, max_size=n)),
            "obstacle_rel": draw(st.lists(vec2, max_size=3)), "boundary": draw(vec2),
            "heading": draw(finite), "position": draw(st.none() | vec2)}


@st.composite
def state_dicts(draw: st.DrawFn) -> dict[str, Any]:
    n = draw(st.integers(0, 5))
    k = draw(st.sampled_from([0, n]))
    return {"kind": "state", "tick": draw(ticks), "t": draw(finite),
            "agent_ids": [f"a{i}" for i in range(n)],
            "pose": draw(st.lists(st.tuples(finite, finite, finite).map(list), min_size=n,
                                  max_size=n)),
            "control": draw(st.lists(vec2, min_size=k, max_size=k)),
            "phi": draw(st.lists(floats, min_size=k, max_size=k)),  # NaN for a missed command
            "metrics": draw(st.dictionaries(st.text(max_size=8), st.none() | finite,
                                            max_size=4))}


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**63 - 1) | floats | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner,
                                                                 max_size=3),
    max_leaves=10,
)
valid = st.one_of(
    st.builds(lambda tick, c, phi: {"kind": "command", "tick": tick, "control": c, "phi": phi},
              ticks, vec2, finite).map(lambda d: (CommandMsg, d)),
    sensor_dicts().map(lambda d: (SensorMsg, d)),
    state_dicts().map(lambda d: (StateMsg, d)),
    st.builds(lambda kind, tick, t, extra: {"kind": kind, "tick": tick, "t": t, **extra},
              st.text(max_size=12), ticks, st.none() | floats,
              st.dictionaries(st.text(max_size=6).filter(
                  lambda k: k not in ("kind", "tick", "t")), json_values, max_size=4),
              ).map(lambda d: (EventMsg, d)),
    st.builds(lambda kind, reason: {"kind": kind, "reason": reason},
              st.sampled_from(["start", "stop"]), st.text(max_size=20)).map(
        lambda d: (ControlMsg, d)),
)


def bits(value: object) -> object:
    """Floats as their 64 bits (so -0.0 != 0.0 and NaN == NaN), tuples as lists."""
    if isinstance(value, float):
        return struct.pack("<d", value)
    if isinstance(value, dict):
        return {k: bits(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [bits(v) for v in value]
    return value


@settings(max_examples=300)
@given(case=valid)
def test_valid_messages_round_trip_bit_for_bit(case: tuple[type[BaseModel], dict[str, Any]],
                                                ) -> None:
    model, data = case
    msg = decode(pack(data), model)
    # (optional fields a sender leaves out, such as a command's message, stay out)
    assert bits(msg.model_dump(exclude_unset=True)) == bits(data)
    assert pack(msg.model_dump(exclude_unset=True)) == pack(data)


@settings(max_examples=300)
@given(case=valid, data=st.data())
def test_one_wrong_field_is_a_wire_error_or_still_valid(
    case: tuple[type[BaseModel], dict[str, Any]], data: st.DataObject,
) -> None:
    model, message = case
    field = data.draw(st.sampled_from([*message, "extra"]))
    action = data.draw(st.sampled_from(["replace", "delete"]))
    if action == "delete":
        message.pop(field, None)
    else:
        message[field] = data.draw(structures)
    check_decoded(msgpack.packb(message, use_bin_type=True), model)


# -- the world's inbox ----------------------------------------------------------------

AGENTS = ("a0", "a1", "a2")
KEYS = [keys.command(RUN, a) for a in AGENTS] + [
    keys.command(RUN, "intruder"), keys.command("other-run", "a0"), keys.sensor(RUN, "a0"),
    keys.state(RUN), f"tether/{RUN}/agents/a0/x/command", f"tether/{RUN}/agents//command",
    "tether/" + RUN + "/agents/" + "a" * 300 + "/command",
]


def command(tick: int, control: tuple[float, ...] = (0.5, -0.5), phi: float = 0.25,
            kind: str = "command") -> bytes:
    return pack({"kind": kind, "tick": tick, "control": list(control), "phi": phi})


def tick_of(payload: bytes) -> tuple[bytes, int | None]:
    """The payload and its tick if it is a valid CommandMsg (the codec is tested above)."""
    try:
        return payload, decode(payload, CommandMsg).tick
    except WireError:
        return payload, None


def payloads(tick: int) -> st.SearchStrategy[tuple[bytes, int | None]]:
    """(payload, the tick of a valid CommandMsg, or None if it is not one)."""
    good = st.builds(lambda t, u, w, p: command(t, (u, w), p),
                     st.sampled_from([tick, tick, tick - 1, tick + 1, 0, 10**9]),
                     finite, finite, finite)
    bad = st.one_of(
        st.binary(max_size=30),
        st.builds(lambda v: command(tick, (v, 0.0)), st.sampled_from([math.nan, math.inf])),
        st.just(command(tick, phi=math.nan)),
        st.just(command(tick, (1.0, 2.0, 3.0))),
        st.just(command(tick, kind="state")),
        st.just(command(-1)),
        st.just(pack({"kind": "command", "tick": tick, "control": [0.0, 0.0]})),
        structures.map(lambda d: msgpack.packb(d, use_bin_type=True)),
    )
    return st.one_of(good, bad).map(tick_of)


def expected_reason(key: str, tick_of: int | None, tick: int, ignore: set[int],
                    taken: set[int]) -> str | None:
    """Why the inbox must drop this sample, or None if it must take it."""
    if key not in KEYS[: len(AGENTS)]:
        return "unknown_agent"
    if tick_of is None:
        return "malformed"
    if tick_of != tick:
        return "stale_tick" if tick_of < tick else "future_tick"
    idx = KEYS.index(key)
    if idx in ignore:
        return "fault_injected"
    return "duplicate" if idx in taken else None


@settings(max_examples=200)
@given(data=st.data(), rounds=st.integers(1, 3), first=st.integers(0, 5))
def test_inbox_takes_the_first_valid_command_of_each_agent(data: st.DataObject, rounds: int,
                                                           first: int) -> None:
    inbox = CommandInbox(RUN, AGENTS)
    total = 0
    for tick in range(first, first + rounds):
        ignore = data.draw(st.sets(st.integers(0, len(AGENTS) - 1), max_size=1))
        inbox.open(tick, ignore=set(ignore))
        offers = data.draw(st.lists(st.tuples(st.sampled_from(KEYS), payloads(tick)),
                                    max_size=25))
        want: dict[int, bytes] = {}
        reasons: dict[tuple[str, str], int] = {}
        for key, (payload, tick_of) in offers:
            reason = expected_reason(key, tick_of, tick, ignore, set(want))
            if reason is None:
                want[KEYS.index(key)] = payload
            else:
                reasons[(key[:200], reason)] = reasons.get((key[:200], reason), 0) + 1
            inbox.offer(key, payload)
        got = inbox.wait(0.0)
        assert sorted(got) == sorted(want)
        for idx, payload in want.items():  # the very command that came first
            msg = decode(payload, CommandMsg)
            assert (got[idx].tick, got[idx].control, got[idx].phi) == (
                msg.tick, msg.control, msg.phi)
        drops = inbox.take_drops()
        assert {(k, r): n for k, r, n in drops} == reasons
        total += len(offers) - len(want)
        assert sum(n for _, _, n in drops) == len(offers) - len(want)
    assert inbox.dropped_total == total


def test_inbox_counts_every_sample_under_concurrent_floods() -> None:
    """Four threads offer garbage and valid commands at once: nothing is lost or doubled."""
    inbox = CommandInbox(RUN, AGENTS)
    inbox.open(7)
    good = [command(7, (float(k), 0.0)) for k in range(3)]
    junk = [b"\xff", command(6), command(8), command(7, (math.nan, 0.0)), pack({"kind": "x"})]
    per_thread = 2000

    def flood(seed: int) -> None:
        for k in range(per_thread):
            key = KEYS[(seed + k) % len(KEYS)]
            payload = good[k % 3] if k % 7 == 0 else junk[(seed * k) % len(junk)]
            inbox.offer(key, payload)

    threads = [threading.Thread(target=flood, args=(s,)) for s in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    got = inbox.wait(0.0)
    assert sorted(got) == [0, 1, 2]
    drops = inbox.take_drops()
    assert sum(n for _, _, n in drops) == inbox.dropped_total == 4 * per_thread - 3
    assert {r for _, r, _ in drops} >= {"unknown_agent", "malformed", "stale_tick",
                                        "future_tick", "duplicate"}
    assert all(len(k) <= 200 for k, _, _ in drops)
