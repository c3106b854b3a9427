"""The per-agent wire mode (the default): one SensorMsg per agent and tick on the agent's
own sensor key, one CommandMsg back on its command key. Encoding and decoding, paired.

Senders build plain dicts (float64 throughout: msgpack packs Python floats as
doubles, and ``ndarray.tolist`` yields Python floats, so nothing is rounded).

Every tick each agent decodes one SensorMsg and the world decodes one
CommandMsg per agent; pydantic validation is most of that cost. The readers
here (:func:`reading_of`, :func:`command_of`) first check, in plain Python, for
the exact shape the world and the agents send (msgpack floats, lists, every key
present, the bounds of the wire models); a message of that shape is valid, and
is taken as it is. Anything else (ints for floats, missing or extra keys, NaN,
garbage) goes the pydantic way, which accepts it as
:func:`tether_bus.codec.decode` would or raises the same WireError. The checks
only ever skip work, never change an answer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from tether_bus.codec import decode, pack, unpack
from tether_core.controllers import Command
from tether_core.reading import BatchReading, SensorReading
from tether_schemas.wire import MAX_TICK, AnswerMsg, CommandMsg, SensorMsg, same_lengths

_SENSOR_KEYS = frozenset(SensorMsg.model_fields)
_COMMAND_KEYS = frozenset(CommandMsg.model_fields)
_isfinite = math.isfinite


# -- world -> agent ----------------------------------------------------------------------


def sensor_message(r: SensorReading) -> dict[str, Any]:
    """The wire form of a reading (exact: every float stays a float64)."""
    return {
        "kind": "sensor",
        "tick": r.tick,
        "t": r.t,
        "neighbor_ids": list(r.neighbor_ids),
        "neighbor_rel": r.neighbor_rel,
        "neighbor_heading": r.neighbor_heading,
        "obstacle_rel": r.obstacle_rel,
        "boundary": r.boundary,
        "heading": r.heading,
        "position": r.position,
    }


def sensor_payloads(b: BatchReading, agent_ids: Sequence[str]) -> list[bytes]:
    """The packed SensorMsg of every agent of ``b`` (``agent_ids``: the scenario's ids)."""
    return [pack(sensor_message(r)) for r in b.readings(agent_ids)]


def reading_from(msg: SensorMsg) -> SensorReading:
    """Back from the wire to the reading the controllers take (the same floats)."""
    return SensorReading(
        tick=msg.tick,
        t=msg.t,
        neighbor_ids=tuple(msg.neighbor_ids),
        neighbor_rel=msg.neighbor_rel,
        neighbor_heading=msg.neighbor_heading,
        obstacle_rel=msg.obstacle_rel,
        boundary=msg.boundary,
        heading=msg.heading,
        position=msg.position,
    )


def reading_of(payload: bytes) -> SensorReading:
    """``reading_from(decode(payload, SensorMsg))``, faster for well-formed messages."""
    d = unpack(payload)
    if type(d) is dict and d.keys() == _SENSOR_KEYS and d["kind"] == "sensor":
        ids, rel, heading = d["neighbor_ids"], d["neighbor_rel"], d["neighbor_heading"]
        position = d["position"]
        if (_tick(d["tick"]) and _number(d["t"]) and _number(d["heading"])
                and type(ids) is list and all(type(j) is str for j in ids)
                and _pairs(rel) and type(heading) is list and all(_number(h) for h in heading)
                and same_lengths(ids, rel, heading)
                and _pairs(d["obstacle_rel"]) and _pair(d["boundary"])
                and (position is None or _pair(position))):
            return SensorReading(tick=d["tick"], t=d["t"], neighbor_ids=tuple(ids),
                                 neighbor_rel=rel, neighbor_heading=heading,
                                 obstacle_rel=d["obstacle_rel"], boundary=d["boundary"],
                                 heading=d["heading"], position=position)
    return reading_from(decode(payload, SensorMsg))


# -- agent -> world ----------------------------------------------------------------------


def command_message(c: Command) -> dict[str, Any]:
    return {"kind": "command", "tick": c.tick, "control": list(c.control), "phi": c.phi}


def command_from(msg: CommandMsg) -> Command:
    return Command(msg.tick, msg.control, msg.phi)


def command_of(payload: bytes) -> Command:
    """``command_from(decode(payload, CommandMsg))``, faster for well-formed messages."""
    command = _fast_command(unpack(payload))
    return command if command is not None else command_from(decode(payload, CommandMsg))


def no_command_message(tick: int, reason: str, error: str) -> dict[str, Any]:
    """An agent's answer without a command: its controller raised (``controller_error``)
    or answered something that is not a command (``invalid_command``)."""
    return {"kind": "no_command", "tick": tick, "reason": reason, "error": error[:500]}


# A tick's answer without a command: (tick, reason, error).
NoCommand = tuple[int, str, str]


def answer_of(payload: bytes) -> Command | NoCommand:
    """What an agent put on its command key: a command (fast, as :func:`command_of`), or
    why it has none; a WireError for anything else."""
    command = _fast_command(unpack(payload))
    if command is not None:
        return command
    msg = decode(payload, AnswerMsg).root
    if isinstance(msg, CommandMsg):
        return command_from(msg)
    return msg.tick, msg.reason, msg.error


def _fast_command(d: Any) -> Command | None:
    if (type(d) is dict and d.keys() == _COMMAND_KEYS and d["kind"] == "command"
            and _tick(d["tick"]) and _pair(d["control"]) and _number(d["phi"])):
        control = d["control"]
        return Command(d["tick"], (control[0], control[1]), d["phi"])
    return None


# -- the plain shape checks --------------------------------------------------------------


def _number(x: Any) -> bool:
    return type(x) is float and _isfinite(x)


def _pair(p: Any) -> bool:
    return type(p) is list and len(p) == 2 and _number(p[0]) and _number(p[1])


def _pairs(v: Any) -> bool:
    return type(v) is list and all(_pair(p) for p in v)


def _tick(k: Any) -> bool:
    return type(k) is int and 0 <= k <= MAX_TICK
