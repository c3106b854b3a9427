"""msgpack encoding of the wire messages, and validation at the receiving edge.

Senders build plain dicts (float64 throughout: msgpack packs Python floats as
doubles, and ``ndarray.tolist`` yields Python floats, so nothing is rounded).
Receivers call :func:`decode`, which turns any malformed payload into a
:class:`WireError` rather than an exception from msgpack or pydantic.
"""

from __future__ import annotations

from typing import Any, TypeVar

import msgpack
from pydantic import BaseModel, ValidationError

from tether_core.controllers import Command
from tether_core.errors import TetherError
from tether_core.sensing import SensorReading
from tether_schemas.wire import CommandMsg, SensorMsg

M = TypeVar("M", bound=BaseModel)

# A sensor message for 10,000 neighbours is ~0.5 MB; nothing legitimate is bigger.
MAX_PAYLOAD = 16 * 1024 * 1024


class WireError(TetherError):
    """A payload that is not a valid message of the expected kind."""


def pack(message: dict[str, Any]) -> bytes:
    return msgpack.packb(message, use_bin_type=True)


def decode(payload: bytes, model: type[M]) -> M:
    """Unpack and validate one message; any fault becomes a WireError naming it."""
    if len(payload) > MAX_PAYLOAD:
        raise WireError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    try:
        data = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises many types on garbage
        raise WireError(f"not msgpack: {type(exc).__name__}") from None
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "message"
        raise WireError(f"not a {model.__name__}: {where}: {first['msg']}") from None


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


def command_message(c: Command) -> dict[str, Any]:
    return {"kind": "command", "tick": c.tick, "control": list(c.control), "phi": c.phi}


def command_from(msg: CommandMsg) -> Command:
    return Command(msg.tick, msg.control, msg.phi)
