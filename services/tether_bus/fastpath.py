"""Faster ways through the codec for the lock-step's hottest messages, same results.

Every tick each agent decodes one SensorMsg and the world decodes one
CommandMsg per agent; pydantic validation is most of that cost. The readers
here first check, in plain Python, for the exact shape the world and the
agents send (msgpack floats, lists, every key present); a message of that
shape is valid, and is taken as it is. Anything else (ints for floats, missing
or extra keys, NaN, garbage) goes the pydantic way, which accepts it as
:func:`tether_bus.codec.decode` would or raises the same WireError. The
checks only ever skip work, never change an answer.

The world's side, :func:`sensor_payloads`, packs every reading straight from
the sensor's arrays (the same dicts as ``sensor_message``, without building a
SensorReading per agent first).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import msgpack

from tether_bus.codec import MAX_PAYLOAD, command_from, decode, pack, reading_from
from tether_core.batch import BatchReading
from tether_core.controllers import Command
from tether_core.sensing import SensorReading
from tether_schemas.wire import CommandMsg, SensorMsg

_SENSOR_KEYS = frozenset(SensorMsg.model_fields)
_COMMAND_KEYS = frozenset(CommandMsg.model_fields)
_MAX_TICK = 10**9
_isfinite = math.isfinite


def _unpack(payload: bytes) -> Any:
    if len(payload) > MAX_PAYLOAD:
        return None
    try:
        return msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception:  # garbage: the slow way names the fault
        return None


def _number(x: Any) -> bool:
    return type(x) is float and _isfinite(x)


def _pair(p: Any) -> bool:
    return type(p) is list and len(p) == 2 and _number(p[0]) and _number(p[1])


def _pairs(v: Any) -> bool:
    return type(v) is list and all(_pair(p) for p in v)


def _tick(k: Any) -> bool:
    return type(k) is int and 0 <= k <= _MAX_TICK


def reading_of(payload: bytes) -> SensorReading:
    """``reading_from(decode(payload, SensorMsg))``, faster for well-formed messages."""
    d = _unpack(payload)
    if type(d) is dict and d.keys() == _SENSOR_KEYS and d["kind"] == "sensor":
        ids, rel, heading = d["neighbor_ids"], d["neighbor_rel"], d["neighbor_heading"]
        position = d["position"]
        if (_tick(d["tick"]) and _number(d["t"]) and _number(d["heading"])
                and type(ids) is list and all(type(j) is str for j in ids)
                and _pairs(rel) and type(heading) is list and all(_number(h) for h in heading)
                and len(ids) == len(rel) == len(heading)
                and _pairs(d["obstacle_rel"]) and _pair(d["boundary"])
                and (position is None or _pair(position))):
            return SensorReading(tick=d["tick"], t=d["t"], neighbor_ids=tuple(ids),
                                 neighbor_rel=rel, neighbor_heading=heading,
                                 obstacle_rel=d["obstacle_rel"], boundary=d["boundary"],
                                 heading=d["heading"], position=position)
    return reading_from(decode(payload, SensorMsg))


def command_of(payload: bytes) -> Command:
    """``command_from(decode(payload, CommandMsg))``, faster for well-formed messages."""
    d = _unpack(payload)
    if (type(d) is dict and d.keys() == _COMMAND_KEYS and d["kind"] == "command"
            and _tick(d["tick"]) and _pair(d["control"]) and _number(d["phi"])):
        control = d["control"]
        return Command(d["tick"], (control[0], control[1]), d["phi"])
    return command_from(decode(payload, CommandMsg))


def tick_of_state(payload: bytes) -> int | None:
    """Just the tick of a StateMsg payload (None if it is not one): for those that only
    follow the clock, and would otherwise validate every pose of every tick."""
    d = _unpack(payload)
    if type(d) is dict and d.get("kind") == "state" and _tick(d.get("tick")):
        return int(d["tick"])
    return None


def sensor_payloads(b: BatchReading, agent_ids: Sequence[str]) -> list[bytes]:
    """The packed SensorMsg of every agent of ``b`` (what ``sensor_message`` packs)."""
    head = {"kind": "sensor", "tick": b.tick, "t": b.t}
    return [pack(head | fields) for fields in b.per_agent(agent_ids)]
