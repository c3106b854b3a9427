"""The codec's fast paths give exactly what the pydantic path gives, or the same refusal."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tether_bus.agentwire import (
    command_from,
    command_message,
    command_of,
    command_payload,
    reading_from,
    reading_of,
    sensor_message,
    sensor_payload,
    sensor_payloads,
)
from tether_bus.codec import decode, pack
from tether_core.controllers import Command
from tether_core.errors import WireError
from tether_schemas.loading import load_scenario
from tether_schemas.wire import CommandMsg, SensorMsg
from tether_world.simulation import Simulation

ROOT = Path(__file__).resolve().parent.parent
SIM = Simulation(load_scenario(ROOT / "scenarios" / "unicycle_rendezvous.yaml"))
MESSAGES = [sensor_message(r) for r in SIM.readings()]


def slow_reading(payload: bytes) -> Any:
    try:
        return reading_from(decode(payload, SensorMsg))
    except WireError as exc:
        return exc.__class__


def fast_reading(payload: bytes) -> Any:
    try:
        return reading_of(payload)
    except WireError as exc:
        return exc.__class__


def same(a: Any, b: Any) -> bool:
    """Equal, with sequences compared by value whatever their type (list or tuple)."""
    if dataclasses.is_dataclass(a) and dataclasses.is_dataclass(b):
        return all(same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        return a.hex() == b.hex() or (math.isnan(a) and math.isnan(b))
    return type(a) is type(b) and a == b


def test_the_world_packs_the_same_bytes_straight_from_its_arrays() -> None:
    payloads = sensor_payloads(SIM.read_batch(), SIM.agent_ids)
    assert payloads == [pack(m) for m in MESSAGES]


def test_well_formed_messages_read_the_same() -> None:
    for message in MESSAGES:
        payload = pack(message)
        assert same(fast_reading(payload), slow_reading(payload))
    command = pack(command_message(Command(7, (0.25, -1e-300), 0.5)))
    assert command_of(command) == command_from(decode(command, CommandMsg))


LEAVES = st.one_of(st.none(), st.booleans(), st.integers(-2, 2**40), st.text(max_size=3),
                   st.floats(allow_nan=True, allow_infinity=True), st.binary(max_size=3),
                   st.lists(st.floats(-1e3, 1e3), max_size=3))


@given(which=st.integers(0, len(MESSAGES) - 1), field=st.sampled_from(sorted(MESSAGES[0])),
       value=LEAVES, drop=st.booleans())
def test_damaged_sensor_messages_get_the_same_answer(which: int, field: str, value: Any,
                                                     drop: bool) -> None:
    message = dict(MESSAGES[which])
    if drop:
        del message[field]
    else:
        message[field] = value
    payload = pack(message)
    assert same(fast_reading(payload), slow_reading(payload))


@given(st.dictionaries(st.sampled_from(["kind", "tick", "control", "phi", "x"]), LEAVES,
                       max_size=5), st.binary(max_size=20))
def test_any_command_payload_gets_the_same_answer(fields: dict[str, Any], junk: bytes) -> None:
    for payload in (msgpack.packb(fields), junk,
                    pack({"kind": "command", "tick": 1, "control": [1.0, 2.0], "phi": 0.0}
                         | fields)):
        try:
            want: Any = command_from(decode(payload, CommandMsg))
        except WireError:
            want = WireError
        try:
            got: Any = command_of(payload)
        except WireError:
            got = WireError
        assert same(got, want)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), 1, True])
def test_a_non_finite_or_non_float_neighbour_is_not_taken_as_it_is(bad: Any) -> None:
    message = dict(MESSAGES[0])
    message["neighbor_rel"] = [[bad, 0.0], *message["neighbor_rel"][1:]]
    payload = pack(message)
    assert same(fast_reading(payload), slow_reading(payload))


NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-3, 3))


# (each edge of msgpack's int sizes, and past the wire's last tick)
@given(st.one_of(st.sampled_from([0, 127, 128, 255, 256, 65535, 65536, 10**9, 10**9 + 1, -1]),
                 st.integers(0, 10**9 + 1)),
       NUMBERS, NUMBERS, NUMBERS, st.sampled_from(["", "too big"]))
def test_a_command_packs_to_the_bytes_of_its_message(tick: int, x: Any, y: Any, phi: Any,
                                                    error: str) -> None:
    command = Command(tick, (x, y), phi, message_error=error)
    try:
        want: Any = pack(command_message(command))
    except (OverflowError, ValueError) as exc:
        want = type(exc)
    try:
        got: Any = command_payload(command)
    except (OverflowError, ValueError) as exc:
        got = type(exc)
    assert got == want


def test_readings_with_messages_and_own_states_pack_as_their_messages() -> None:
    sim = Simulation(load_scenario(ROOT / "scenarios" / "unicycle_rendezvous.yaml"))
    batch = sim.read_batch()
    n = batch.n
    with_both = dataclasses.replace(
        batch.with_messages(np.arange(n + 1, dtype=np.intp), np.zeros(n, dtype=np.intp),
                            [pack(k) for k in range(n)]),
        own_names=("vx",), own=np.ones((n, 1)))
    for b in (batch, with_both):
        assert sensor_payloads(b, sim.agent_ids) == [sensor_payload(r)
                                                     for r in b.readings(sim.agent_ids)]
        assert [reading_of(p) for p in sensor_payloads(b, sim.agent_ids)] == b.readings(
            sim.agent_ids)


@pytest.mark.parametrize("field", ["x", "y", "phi"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), 1, True, None])
def test_a_command_not_of_finite_floats_is_not_taken_as_it_is(field: str, bad: Any) -> None:
    values = {"x": 1.0, "y": 2.0, "phi": 0.5} | {field: bad}
    payload = pack({"kind": "command", "tick": 300, "control": [values["x"], values["y"]],
                    "phi": values["phi"]})
    try:
        want: Any = command_from(decode(payload, CommandMsg))
    except WireError:
        want = WireError
    try:
        got: Any = command_of(payload)
    except WireError:
        got = WireError
    assert same(got, want)
