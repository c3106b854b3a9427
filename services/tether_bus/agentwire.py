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

import dataclasses
import itertools
import math
import struct
from collections.abc import Sequence
from typing import Any

import msgpack

from tether_bus.codec import decode, pack, pack_message, pack_with_raw, raw_map, unpack
from tether_core.controllers import Command
from tether_core.reading import BatchReading, SensorReading
from tether_schemas.wire import (
    MAX_MESSAGES,
    MAX_OWN,
    MAX_TICK,
    AnswerMsg,
    CommandMsg,
    SensorMsg,
    same_lengths,
)

# The keys a world and an agent send (messages only when there are any).
_SENSOR_KEYS = frozenset(SensorMsg.model_fields) - {"messages", "own"}
_COMMAND_KEYS = frozenset(CommandMsg.model_fields) - {"message", "message_error"}
_OPTIONAL_COMMAND_KEYS = frozenset({"message", "message_error"})
_isfinite = math.isfinite


# -- world -> agent ----------------------------------------------------------------------


def sensor_message(r: SensorReading) -> dict[str, Any]:
    """The wire form of a reading (exact: every float stays a float64), without its
    messages (:func:`sensor_payload` adds them as they are, packed); its own state only
    when its plant has one (old outside agents never see the key)."""
    out = {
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
    if r.own:
        out["own"] = dict(r.own)
    return out


def sensor_payload(r: SensorReading) -> bytes:
    """The packed SensorMsg of a reading, its messages' bytes spliced in as they are."""
    if not r.messages:
        return pack(sensor_message(r))
    return pack_with_raw(sensor_message(r), {"messages": raw_map(dict(r.messages))})


def sensor_payloads(b: BatchReading, agent_ids: Sequence[str]) -> list[bytes]:
    """The packed SensorMsg of every agent of ``b`` (``agent_ids``: the scenario's ids).

    A batch without messages and own states (each tick of most runs) goes straight from
    its lists to the messages, in :func:`sensor_message`'s order (the same bytes), with
    no SensorReading on the way and one packer for all of them."""
    if b.message_starts is not None or b.own is not None:
        return [sensor_payload(r) for r in b.readings(agent_ids)]
    ids = [agent_ids[j] for j in b.neighbor.tolist()]
    rel, heading = b.neighbor_rel.tolist(), b.neighbor_heading.tolist()
    obstacles = b.obstacle_rel.tolist()
    starts, ostarts = b.starts.tolist(), b.obstacle_starts.tolist()
    boundary, own, where = b.boundary.tolist(), b.heading.tolist(), b.position.tolist()
    informed = b.informed.tolist()
    put = msgpack.Packer(use_bin_type=True).pack  # (this thread's own: a Packer has a buffer)
    tick, t = b.tick, b.t
    out = []
    for r in range(b.n):
        lo, hi, olo, ohi = starts[r], starts[r + 1], ostarts[r], ostarts[r + 1]
        out.append(put({"kind": "sensor", "tick": tick, "t": t, "neighbor_ids": ids[lo:hi],
                        "neighbor_rel": rel[lo:hi], "neighbor_heading": heading[lo:hi],
                        "obstacle_rel": obstacles[olo:ohi], "boundary": boundary[r],
                        "heading": own[r], "position": where[r] if informed[r] else None}))
    return out


def _packed_messages(messages: dict[str, Any]) -> dict[str, bytes]:
    """Received messages as the bytes the world routed (packed again: the same bytes)."""
    return {sender: pack(value) for sender, value in messages.items()}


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
        messages=_packed_messages(msg.messages),
        own=dict(msg.own),
    )


def reading_of(payload: bytes) -> SensorReading:
    """``reading_from(decode(payload, SensorMsg))``, faster for well-formed messages."""
    d = unpack(payload)
    reading = _fast_reading(d) if type(d) is dict else None
    return reading if reading is not None else reading_from(decode(payload, SensorMsg))


def _fast_reading(d: dict[str, Any]) -> SensorReading | None:
    """The reading of a message of exactly the shape the world sends, else None.

    Every tick of every agent comes this way, so the checks work on whole lists at once
    (the set of the items' types, one sum for finiteness: any inf or NaN makes it
    non-finite; so may an overflow of finite values, which then just takes the slow
    way) instead of a Python call per number.
    """
    messages = d.pop("messages", _MISSING)
    own = d.pop("own", _MISSING)
    if d.keys() != _SENSOR_KEYS or d["kind"] != "sensor":
        return None
    messages = {} if messages is _MISSING else messages
    own = {} if own is _MISSING else own
    tick, ids, rel, heading = d["tick"], d["neighbor_ids"], d["neighbor_rel"], d["neighbor_heading"]
    obstacles, boundary, position = d["obstacle_rel"], d["boundary"], d["position"]
    if not (type(tick) is int and 0 <= tick <= MAX_TICK and type(ids) is list
            and type(rel) is list and type(heading) is list and type(obstacles) is list
            and type(boundary) is list and len(boundary) == 2
            and same_lengths(ids, rel, heading) and type(messages) is dict
            and len(messages) <= MAX_MESSAGES and type(own) is dict and len(own) <= MAX_OWN):
        return None
    if (ids and {*map(type, ids)} != _STR) or (messages and {*map(type, messages)} != _STR) or (
            own and {*map(type, own)} != _STR):
        return None
    pairs = rel + obstacles
    if pairs and ({*map(type, pairs)} != _LIST or {*map(len, pairs)} != _TWO):
        return None
    floats = [d["t"], d["heading"], *boundary, *heading, *_chain(pairs), *own.values()]
    if position is not None:
        if type(position) is not list or len(position) != 2:
            return None
        floats += position
    if {*map(type, floats)} != _FLOAT or not _isfinite(sum(floats)):
        return None
    reading = _new(SensorReading)
    # (the frozen dataclass's __init__ sets each field through object.__setattr__)
    reading.__dict__.update(tick=tick, t=d["t"], neighbor_ids=tuple(ids), neighbor_rel=rel,
                            neighbor_heading=heading, obstacle_rel=obstacles,
                            boundary=boundary, heading=d["heading"], position=position,
                            messages=_packed_messages(messages) if messages else {}, own=own)
    return reading


_MISSING: Any = object()
_STR, _LIST, _FLOAT, _TWO = {str}, {list}, {float}, {2}
_chain = itertools.chain.from_iterable
_new = object.__new__
# _fast_reading sets every field of a SensorReading itself.
assert {f.name for f in dataclasses.fields(SensorReading)} == {
    "tick", "t", "neighbor_ids", "neighbor_rel", "neighbor_heading", "obstacle_rel",
    "boundary", "heading", "position", "messages", "own"}, "SensorReading's fields changed"


# -- agent -> world ----------------------------------------------------------------------


def command_message(c: Command) -> dict[str, Any]:
    """The wire form of a command, without its message (:func:`command_payload`)."""
    out = {"kind": "command", "tick": c.tick, "control": list(c.control), "phi": c.phi}
    if c.message_error:
        out["message_error"] = c.message_error[:500]
    return out


def command_payload(c: Command) -> bytes:
    """The packed CommandMsg, its message's bytes spliced in as they are."""
    if c.message is None:
        return _plain_command(c) or pack(command_message(c))
    return pack_with_raw(command_message(c), {"message": c.message})


def _plain_command(c: Command) -> bytes | None:
    """:func:`pack` of the command_message of a command without message or error (each
    agent's every tick), as msgpack lays its bytes out; None for any other."""
    tick, (x, y), phi = c.tick, c.control, c.phi
    if (c.message_error or type(tick) is not int or not 0 <= tick <= MAX_TICK
            or type(x) is not float or type(y) is not float or type(phi) is not float):
        return None
    # The tick as msgpack packs an int: a positive fixint, else a uint 8, 16 or 32.
    layout, head = (_COMMAND[0] if tick < 0x80 else _COMMAND[1] if tick < 0x100
                    else _COMMAND[2] if tick < 0x10000 else _COMMAND[3])
    return layout.pack(head, tick, _CONTROL, x, 0xCB, y, _PHI, phi)


_CONTROL = b"\xa7control\x92\xcb"
_PHI = b"\xa3phi\xcb"


def _command_layout(tick_head: bytes, tick_format: str) -> tuple[struct.Struct, bytes]:
    """The bytes of {"kind": "command", "tick": k, "control": [x, y], "phi": phi}, floats
    as float 64, the tick with the given msgpack head and struct format: (layout, head)."""
    head = b"\x84\xa4kind\xa7command\xa4tick" + tick_head
    return struct.Struct(f">{len(head)}s{tick_format}{len(_CONTROL)}sdBd{len(_PHI)}sd"), head


_COMMAND = (_command_layout(b"", "B"), _command_layout(b"\xcc", "B"),
            _command_layout(b"\xcd", "H"), _command_layout(b"\xce", "I"))


# The world's bound on a message's packed size (network.max_message_bytes), for readers
# that take a command off the bus.
NO_LIMIT = 1 << 30


def command_from(msg: CommandMsg, limit: int = NO_LIMIT) -> Command:
    return _with_message(Command(msg.tick, msg.control, msg.phi,
                                 message_error=msg.message_error), msg.message, limit)


def _with_message(command: Command, value: Any, limit: int) -> Command:
    """The command with its message packed as the world routes it, or why it cannot be."""
    if value is None:
        return command
    try:
        packed = pack_message(value, limit)
    except ValueError as exc:
        return Command(command.tick, command.control, command.phi,
                       message_error=str(exc)[:500])
    return Command(command.tick, command.control, command.phi, message=packed,
                   message_error=command.message_error)


def command_of(payload: bytes, limit: int = NO_LIMIT) -> Command:
    """``command_from(decode(payload, CommandMsg))``, faster for well-formed messages."""
    command = _fast_command(unpack(payload), limit)
    return command if command is not None else command_from(decode(payload, CommandMsg),
                                                            limit)


def no_command_message(tick: int, reason: str, error: str) -> dict[str, Any]:
    """An agent's answer without a command: its controller raised (``controller_error``)
    or answered something that is not a command (``invalid_command``)."""
    return {"kind": "no_command", "tick": tick, "reason": reason, "error": error[:500]}


# A tick's answer without a command: (tick, reason, error).
NoCommand = tuple[int, str, str]


def answer_of(payload: bytes, limit: int = NO_LIMIT) -> Command | NoCommand:
    """What an agent put on its command key: a command (fast, as :func:`command_of`), or
    why it has none; a WireError for anything else. A message over ``limit`` bytes is
    not taken (the command is, with the reason in its ``message_error``)."""
    command = _fast_command(unpack(payload), limit)
    if command is not None:
        return command
    msg = decode(payload, AnswerMsg).root
    if isinstance(msg, CommandMsg):
        return command_from(msg, limit)
    return msg.tick, msg.reason, msg.error


def _fast_command(d: Any, limit: int) -> Command | None:
    if type(d) is not dict:
        return None
    if d.keys() == _COMMAND_KEYS:  # no message, no error: every agent's every tick, mostly
        tick, control, phi = d["tick"], d["control"], d["phi"]
        if (type(tick) is int and 0 <= tick <= MAX_TICK and type(control) is list
                and len(control) == 2 and type(x := control[0]) is float
                and type(y := control[1]) is float and type(phi) is float
                and _isfinite(x + y + phi) and d["kind"] == "command"):  # (see _fast_reading)
            return Command(tick, (x, y), phi)
        return None
    if d.keys() - _OPTIONAL_COMMAND_KEYS != _COMMAND_KEYS:
        return None
    error = d.get("message_error", "")
    if (d["kind"] == "command" and _tick(d["tick"]) and _pair(d["control"])
            and _number(d["phi"]) and type(error) is str and len(error) <= 500):
        control = d["control"]
        command = Command(d["tick"], (control[0], control[1]), d["phi"], message_error=error)
        return _with_message(command, d.get("message"), limit)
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
